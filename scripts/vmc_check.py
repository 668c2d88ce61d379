#!/usr/bin/env python3
"""An outside check of egopose's VMC output, with python-osc's parser.

Binds a UDP socket on 127.0.0.1 (port 0: the system picks one), prints `port N` and waits
for VMC bundles until none has come for --idle seconds. Then, against the pose CSV of the
same run (--csv), it checks every frame:
- the messages: /VMC/Ext/Root/Pos, one /VMC/Ext/Bone/Pos per bone, /VMC/Ext/T, /VMC/Ext/OK;
  their type tags (float32 only, never doubles), argument counts and unit quaternions;
- forward kinematics of the bones (Unity axes: egopose's (x, y, z) is (x, z, y)) against the
  CSV's joints: the limb directions within --max-deg degrees, the hip centre within --max-m m,
  on the frames the CSV marks tracked.
Prints one summary line and exits non-zero on the first failed check.

Usage: python3 scripts/vmc_check.py --csv poses.csv [--frames N] [--idle 3]
(needs python-osc: pip install python-osc==1.10.2)
"""
import argparse
import os
import socket
import sys

from pythonosc.osc_bundle import OscBundle
from pythonosc.osc_message import OscMessage
from pythonosc.parsing import osc_types

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from avatar_checks import BONES, LIMBS, check_bones, fail, norm, read_csv  # noqa: E402

PARENT = {"Hips": None, "Spine": "Hips", "Chest": "Spine", "Neck": "Chest", "Head": "Neck",
          "LeftUpperLeg": "Hips", "LeftLowerLeg": "LeftUpperLeg", "LeftFoot": "LeftLowerLeg",
          "LeftToes": "LeftFoot", "RightUpperLeg": "Hips", "RightLowerLeg": "RightUpperLeg",
          "RightFoot": "RightLowerLeg", "RightToes": "RightFoot", "LeftUpperArm": "Chest",
          "LeftLowerArm": "LeftUpperArm", "LeftHand": "LeftLowerArm", "RightUpperArm": "Chest",
          "RightLowerArm": "RightUpperArm", "RightHand": "RightLowerArm"}
TOOL = "vmc_check"


def qmul(a, b):
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def qrot(q, v):
    x, y, z, w = qmul(qmul(q, (v[0], v[1], v[2], 0.0)), (-q[0], -q[1], -q[2], q[3]))
    return (x, y, z)


def messages(dgram):
    """(address, type tags, params) of each message of a bundle."""
    if not OscBundle.dgram_is_bundle(dgram):
        fail(TOOL, "a datagram that is not an OSC bundle")
    out = []
    for m in OscBundle(dgram):
        if not isinstance(m, OscMessage):
            fail(TOOL, "a nested bundle")
        addr, i = osc_types.get_string(m.dgram, 0)
        tags, _ = osc_types.get_string(m.dgram, i)
        out.append((addr, tags, m.params))
    return out


def receive(idle):
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 22)
    sock.bind(("127.0.0.1", 0))
    print(f"port {sock.getsockname()[1]}", flush=True)
    frames, current, sizes = [], [], []
    sock.settimeout(60.0)  # the first frame waits for the model to load
    while True:
        try:
            dgram = sock.recv(65536)
        except socket.timeout:
            break
        sock.settimeout(idle)
        sizes.append(len(dgram))
        for m in messages(dgram):
            current.append(m)
            if m[0] == "/VMC/Ext/OK":
                frames.append(current)
                current = []
    if current:
        fail(TOOL, f"{len(current)} messages after the last /VMC/Ext/OK")
    return frames, sizes


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--csv", required=True)
    ap.add_argument("--idle", type=float, default=3.0)
    ap.add_argument("--max-deg", type=float, default=1.0)
    ap.add_argument("--max-m", type=float, default=0.01)
    a = ap.parse_args()
    frames, sizes = receive(a.idle)
    rows = read_csv(a.csv)
    if len(frames) != len(rows):
        fail(TOOL, f"{len(frames)} VMC frames for {len(rows)} CSV records")
    if max(sizes) >= 1400:
        fail(TOOL, f"a bundle of {max(sizes)} bytes (limit 1400)")
    worst_deg, worst_m, checked = 0.0, 0.0, 0
    for k, (frame, (status, joints)) in enumerate(zip(frames, rows)):
        addrs = [m[0] for m in frame]
        want = ["/VMC/Ext/Root/Pos"] + ["/VMC/Ext/Bone/Pos"] * len(BONES) + ["/VMC/Ext/T", "/VMC/Ext/OK"]
        if addrs != want:
            fail(TOOL, f"frame {k}: messages {addrs}")
        bones = {}
        for addr, tags, params in frame:
            if addr in ("/VMC/Ext/Root/Pos", "/VMC/Ext/Bone/Pos"):
                if tags != ",sfffffff" or len(params) != 8:
                    fail(TOOL, f"frame {k}: {addr} with tags {tags} and {len(params)} arguments")
                q = params[4:8]
                if abs(norm(q) - 1.0) > 1e-4:
                    fail(TOOL, f"frame {k}: {params[0]}: quaternion of length {norm(q)}")
                bones[params[0]] = (tuple(params[1:4]), tuple(q))
            elif addr == "/VMC/Ext/T":
                if tags != ",f":
                    fail(TOOL, f"frame {k}: /VMC/Ext/T tags {tags}")
            elif addr == "/VMC/Ext/OK":
                if tags != ",iiii" or params[:3] != [1, 3, 0]:
                    fail(TOOL, f"frame {k}: /VMC/Ext/OK {tags} {params}")
                want_ok = 0 if status.startswith("invalid") else 1
                if params[3] != want_ok:
                    fail(TOOL, f"frame {k}: tracking {params[3]} for a {status} record")
        if list(bones) != ["root"] + BONES:
            fail(TOOL, f"frame {k}: bones {list(bones)}")
        if status != "tracked":
            continue
        # Forward kinematics in Unity's axes; the root is the identity at the origin.
        pos, rot = {}, {}
        for b in BONES:
            p, q = bones[b]
            par = PARENT[b]
            if par is None:
                pos[b], rot[b] = p, q
            else:
                pos[b] = tuple(x + y for x, y in zip(pos[par], qrot(rot[par], p)))
                rot[b] = qmul(rot[par], q)
        unity = [(x, z, y) for (x, y, z) in joints]
        d, e = check_bones(TOOL, k, pos, unity, LIMBS, a.max_deg, a.max_m)
        worst_deg, worst_m = max(worst_deg, d), max(worst_m, e)
        checked += 1
    print(f"vmc_check: OK: {len(frames)} frames, {len(sizes)} bundles (largest {max(sizes)} B), "
          f"{checked} tracked frames by forward kinematics: worst limb direction "
          f"{worst_deg:.4f} deg, worst hip centre {worst_m * 1000:.3f} mm", flush=True)


if __name__ == "__main__":
    main()

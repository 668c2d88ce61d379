#!/usr/bin/env python3
"""Headless Blender imports egopose's BVH and its bone heads are checked against the pose CSV.

Blender's own BVH importer (bpy.ops.import_anim.bvh, default axes: BVH's Y up, -Z forward,
which puts egopose's world axes back as Blender's) builds an armature; for every frame the
script reads the pose bones' heads in the world and checks, on the valid (tracked or coasting)
frames, that each limb bone and the hips-to-neck line point along the CSV's bone within
--max-deg degrees and that the Hips head is within --max-m m of the CSV's hip centre; and that
the scene has one frame per record at the camera's rate.

Usage: python scripts/blender_bvh_check.py --bvh walk.bvh --csv poses.csv [--fps 25]
(needs the bpy wheel, about 375 MB: python3.11 -m venv /tmp/bpy && /tmp/bpy/bin/pip install
bpy==5.0.1; run it with that venv's python. Too heavy for CI: the README gives its numbers.)
"""
import argparse
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from avatar_checks import check_bones, fail, read_csv  # noqa: E402
from bvh_check import LINES  # noqa: E402

TOOL = "blender_bvh_check"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bvh", required=True)
    ap.add_argument("--csv", required=True)
    ap.add_argument("--fps", type=float, default=25.0)
    ap.add_argument("--max-deg", type=float, default=1.0)
    ap.add_argument("--max-m", type=float, default=0.01)
    a = ap.parse_args()
    import bpy

    bpy.ops.wm.read_factory_settings(use_empty=True)
    res = bpy.ops.import_anim.bvh(filepath=os.path.abspath(a.bvh), global_scale=1.0,
                                  frame_start=1, use_fps_scale=False, update_scene_fps=True,
                                  update_scene_duration=True, rotate_mode="NATIVE")
    if res != {"FINISHED"}:
        fail(TOOL, f"Blender's importer said {res}")
    arm = next(o for o in bpy.context.scene.objects if o.type == "ARMATURE")
    scene = bpy.context.scene
    rows = read_csv(a.csv)
    first, last = arm.animation_data.action.frame_range
    frames = int(round(last - first)) + 1
    if frames != len(rows):
        fail(TOOL, f"Blender has {frames} frames for {len(rows)} CSV records")
    fps = scene.render.fps / scene.render.fps_base
    if abs(fps - a.fps) > 1e-3:
        fail(TOOL, f"Blender's scene runs at {fps} fps, expected {a.fps}")
    worst_deg, worst_m, valid = 0.0, 0.0, 0
    for k, (status, pts) in enumerate(rows):
        if status.startswith("invalid"):
            continue
        scene.frame_set(int(first) + k)
        pos = {b.name: tuple(arm.matrix_world @ b.head) for b in arm.pose.bones}
        d, e = check_bones(TOOL, k, pos, pts, LINES, a.max_deg, a.max_m, "Blender's Hips head")
        worst_deg, worst_m = max(worst_deg, d), max(worst_m, e)
        valid += 1
    print(f"blender_bvh_check: OK: Blender {bpy.app.version_string} imported {frames} frames at "
          f"{fps:g} fps, {len(arm.pose.bones)} bones; {valid} valid frames: worst bone direction "
          f"{worst_deg:.4f} deg, worst Hips head {worst_m * 1000:.3f} mm", flush=True)


if __name__ == "__main__":
    main()

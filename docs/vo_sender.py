# The tracker's side of the VO datagram (docs/vo_datagram.md): one JSON pose per UDP datagram.
# python3 docs/vo_sender.py [PORT [COUNT [HZ]]] sends a slow circle to 127.0.0.1:PORT.
import json, math, socket, sys, time
port, count, hz = (int(a) for a in (sys.argv[1:] + ["5600", "250", "100"][len(sys.argv) - 1:])[:3])
sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
for k in range(count):
    t_ns = time.clock_gettime_ns(time.CLOCK_MONOTONIC)  # the image time, on CLOCK_MONOTONIC
    a = 0.5 * k / hz
    pose = {"t_ns": t_ns, "p": [math.cos(a), math.sin(a), 0.0], "q": [0.0, 0.0, math.sin(a / 2), math.cos(a / 2)], "map_id": 0, "state": "tracking"}
    sock.sendto(json.dumps(pose).encode(), ("127.0.0.1", port))
    time.sleep(1.0 / hz)

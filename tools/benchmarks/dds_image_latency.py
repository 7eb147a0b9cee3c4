# SPDX-License-Identifier: Apache-2.0
"""Publisher-to-subscriber latency of images through Fast DDS, with and without the package's profile.

    .venv/bin/python tools/benchmarks/dds_image_latency.py [--rows 20 100 240 300 480] [--out-dir dds_latency_output]

For each image height (640 wide, bgr8) and each profile (Fast DDS's defaults, ``CNN_FCT_DDS_PROFILE=off``;
the shipped ``dds.LARGE_DATA_PROFILE``) a subscriber process and a publisher process on a ROS domain of their
own (loopback only) exchange ``--frames`` images at ``--rate`` Hz; the publisher serialises each image ahead with
its planned send time as the stamp and publishes the bytes then, so the latency is the wire's alone. Writes
``report.md`` and ``results.json`` with the machine, the command and the medians / p95s.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

PAIR = r"""
import sys, time
import numpy as np
import rclpy
from rclpy.qos import QoSProfile
from rclpy.serialization import serialize_message
from sensor_msgs.msg import Image
from cnn_fct_tracker.dds import use_large_data_profile

role, rows, frames, rate = sys.argv[1], int(sys.argv[2]), int(sys.argv[3]), float(sys.argv[4])
use_large_data_profile()
rclpy.init()
node = rclpy.create_node("dds_latency_" + role)
qos = QoSProfile(depth=10)
if role == "pub":
    publisher = node.create_publisher(Image, "/dds_latency", qos)
    deadline = time.monotonic() + 60
    while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    msg = Image(height=rows, width=640, encoding="bgr8", step=1920,
                data=np.random.default_rng(0).integers(0, 256, rows * 1920, dtype=np.uint8).tobytes())
    start = time.time_ns() + 1_000_000_000
    plan = [start + int(i * 1e9 / rate) for i in range(frames)]
    wire = []
    for due in plan:
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(due, 1_000_000_000)
        wire.append(serialize_message(msg))
    for due, data in zip(plan, wire):
        while time.time_ns() < due:
            time.sleep(0.0003)
        publisher.publish(data)
    time.sleep(1.0)
else:
    latencies = []

    def received(data):
        now = time.time_ns()
        view = memoryview(data)  # CDR: 4-byte encapsulation, then stamp sec (int32), nanosec (uint32)
        sent = int.from_bytes(view[4:8], "little") * 1_000_000_000 + int.from_bytes(view[8:12], "little")
        latencies.append((now - sent) / 1e6)
    node.create_subscription(Image, "/dds_latency", received, qos, raw=True)
    deadline = time.monotonic() + 60 + frames / rate
    while len(latencies) < frames and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(" ".join(f"{value:.3f}" for value in latencies))
"""


def measure(rows: int, profile: bool, frames: int, rate: float) -> list[float]:
    """Latencies (ms) of ``frames`` images of ``rows`` x 640 x 3 bytes, the shipped profile on or off."""
    from cnn_fct_tracker import dds

    env = dds.ros_environment()  # loopback only, a domain of its own
    for name in dds.PROFILE_VARIABLES:
        env.pop(name, None)
    env[dds.PROFILE_SWITCH] = "on" if profile else "off"
    arguments = [str(rows), str(frames), str(rate)]
    subscriber = subprocess.Popen([sys.executable, "-c", PAIR, "sub", *arguments], cwd=REPO, env=env, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    subprocess.run([sys.executable, "-c", PAIR, "pub", *arguments], cwd=REPO, env=env, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=120 + frames / rate)
    out, _ = subscriber.communicate(timeout=120)
    return [float(value) for value in out.split()]


def main(argv: list[str] | None = None) -> int:
    import numpy as np

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rows", type=int, nargs="+", default=[20, 100, 240, 300, 360, 480],
                        help="image heights (640 wide, bgr8: 1920 bytes a row)")
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--rate", type=float, default=25.0, help="images a second")
    parser.add_argument("--out-dir", type=Path, default=Path("dds_latency_output"))
    args = parser.parse_args(argv)
    rows_out = []
    for rows in args.rows:
        for profile in (False, True):
            latencies = np.array(measure(rows, profile, args.frames, args.rate)[10:])  # the first ones warm up
            rows_out.append({"rows": rows, "bytes": rows * 1920, "profile": "shipped 8 MB" if profile else "defaults",
                             "received": int(len(latencies) + 10),
                             "p50_ms": round(float(np.median(latencies)), 2) if len(latencies) else None,
                             "p95_ms": round(float(np.percentile(latencies, 95)), 2) if len(latencies) else None})
            print(json.dumps(rows_out[-1]), flush=True)
    args.out_dir.mkdir(parents=True, exist_ok=True)
    machine = {"platform": platform.platform(), "processor": platform.processor() or platform.machine(),
               "cores": os.cpu_count(), "load": round(os.getloadavg()[0], 2),
               "when": time.strftime("%Y-%m-%d %H:%M:%S")}
    command = " ".join(["tools/benchmarks/dds_image_latency.py", *(argv if argv is not None else sys.argv[1:])])
    (args.out_dir / "results.json").write_text(json.dumps({"machine": machine, "command": command,
                                                           "rows": rows_out}, indent=2) + "\n")
    lines = [f"# Image latency through Fast DDS\n\n`{command}` on {machine}\n",
             "| image (640 wide, bgr8) | bytes | profile | received | p50 (ms) | p95 (ms) |",
             "|---|---|---|---|---|---|"]
    lines += [f"| {r['rows']} rows | {r['bytes']} | {r['profile']} | {r['received']} | {r['p50_ms']} | {r['p95_ms']} |"
              for r in rows_out]
    (args.out_dir / "report.md").write_text("\n".join(lines) + "\n")
    print(f"{args.out_dir / 'report.md'} written")
    return 0


if __name__ == "__main__":
    sys.exit(main())

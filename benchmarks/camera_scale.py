# SPDX-License-Identifier: Apache-2.0
"""K camera pipelines at once (``cnn-fct graph --cameras K``): frames answered, drops and latency per camera.

One synthetic 640x480 scene replayed at its native rate into K namespaces (/cam0 ...), with the default
params file (Otsu regions -> detection -> Kalman tracker on the images), optionally across hosts::

    .venv/bin/python benchmarks/camera_scale.py --cameras 1,2,4 --frames 100 --out-dir camera_scale_output
    .venv/bin/python benchmarks/camera_scale.py --cameras 1,2 --hosts camera,compute,consumer

A run that loses frames is measured, not refused: its frames answered and its drops are the result.
Prints one JSON document (per K: per camera and in total) and a Markdown table.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent


def measure(bag: Path, cameras: int, out: Path, fps: float, hosts: list[str] | None) -> dict:
    """Run ``cameras`` pipelines on ``bag`` at once; return frames answered, drops and latency per camera."""
    from cnn_fct_tracker.graph import GraphConfig, GraphError, latency_summary, ros_environment, run_graphs

    out.mkdir(parents=True, exist_ok=True)
    configs = []
    for k in range(cameras):
        node_parameters = {"bag_player": {"publish_log_path": str(out / f"cam{k}_published.json")},
                           "tracker_node": {"report_path": str(out / f"cam{k}_tracker.json")}}
        configs.append(GraphConfig(bag_path=bag, output_path=out / f"cam{k}.txt", frame_rate=fps,
                                   params_file=REPO / "config" / "pipeline.yaml", namespace=f"/cam{k}",
                                   log_dir=out / f"logs_cam{k}", node_parameters=node_parameters))
    started, error = time.monotonic(), ""
    try:
        run_graphs(configs, ros_environment(), timeout=300, drain=15, hosts=hosts)
    except GraphError as failure:  # frames lost: measured, not refused
        error = str(failure)[:300]
    seconds = time.monotonic() - started
    per_camera = []
    for k in range(cameras):
        published, report = out / f"cam{k}_published.json", out / f"cam{k}_tracker.json"
        summary = latency_summary(published, report, "/camera/image_raw")
        # Throughput: frames answered over the span from the first image published to the last tracks published.
        first = min(json.loads(published.read_text())["/camera/image_raw"].values())
        last = max(wall for _, wall, _ in json.loads(report.read_text())["frames"])
        per_camera.append({"camera": f"cam{k}", "published": summary["frames_published"],
                           "answered": summary["tracks_messages"],
                           "answered_per_s": round(summary["tracks_messages"] / max((last - first) / 1e9, 1e-9), 2),
                           "dropped": summary["frames_published"] - summary["tracks_messages"],
                           "latency_ms_p50": summary["latency_ms_median"], "latency_ms_p95": summary["latency_ms_p95"],
                           "tracker_ms_p50": summary["tracker_processing_ms_median"]})
    return {"cameras": cameras, "hosts": hosts or [], "run_seconds": round(seconds, 1), "error": error,
            "load_average_1min_after": round(os.getloadavg()[0], 2), "per_camera": per_camera}


def markdown(results: list[dict]) -> str:
    """Return the table of the report: one row per K, the worst camera's latency."""
    lines = ["| cameras | answered / published | answered per s: per camera (slowest) / total | dropped | "
             "latency p50 / p95 (ms, worst camera) | tracker p50 (ms, worst camera) | load average after |",
             "|---|---|---|---|---|---|---|"]
    for result in results:
        cams = result["per_camera"]
        answered, published = sum(c["answered"] for c in cams), sum(c["published"] for c in cams)
        rates = [c["answered_per_s"] for c in cams]
        lines.append(f"| {result['cameras']} | {answered} / {published} | {min(rates):.1f} / {sum(rates):.1f} | "
                     f"{sum(c['dropped'] for c in cams)} | {max(c['latency_ms_p50'] for c in cams):.0f} / "
                     f"{max(c['latency_ms_p95'] for c in cams):.0f} | {max(c['tracker_ms_p50'] for c in cams):.1f} | "
                     f"{result['load_average_1min_after']:.1f} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cameras", default="1,2,4", help="comma list of K")
    parser.add_argument("--frames", type=int, default=100)
    parser.add_argument("--fps", type=float, default=25.0, help="the scene's native rate (replayed at it)")
    parser.add_argument("--hosts", default=None, help="comma list of host names (as cnn-fct graph --hosts)")
    parser.add_argument("--out-dir", type=Path, default=Path("camera_scale_output"))
    args = parser.parse_args(argv)
    from cnn_fct_tracker.bags import BagOptions, mot2bag
    from cnn_fct_tracker.core.synth import SynthConfig, generate
    from cnn_fct_tracker.graph import claim_output_dir, remove_earlier_output

    try:
        counts = [int(k) for k in args.cameras.split(",")]
    except ValueError:
        print(f"camera_scale: --cameras must be a comma list of integers, got {args.cameras!r}", file=sys.stderr)
        return 2
    out = claim_output_dir(args.out_dir, "camera-scale")
    for name in ("data", "bag", *(f"K{k}" for k in counts)):
        if (out / name).exists():
            remove_earlier_output(out / name, out, "camera-scale")
    root = generate(SynthConfig(name="SCALE", num_frames=args.frames, frame_rate=args.fps, seed=0), out / "data")
    bag = mot2bag(root, out / "bag", BagOptions(start_time=1.0))
    hosts = args.hosts.split(",") if args.hosts else None
    results = [measure(bag, k, out / f"K{k}", args.fps, hosts) for k in counts]
    print(json.dumps(results, indent=2))
    print(markdown(results))
    return 0


if __name__ == "__main__":
    sys.exit(main())

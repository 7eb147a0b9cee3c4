# SPDX-License-Identifier: Apache-2.0
"""Compressed images measured: decode cost per frame, and tracking through the live graph on raw vs compressed bags.

``decode SEQ_DIR``: every frame of SEQ_DIR/img1 is packed as a raw bgr8 message, a jpeg (``--quality``) and a png
message with the package's conversions (what the nodes run), then converted back to BGR ``--repeat`` times; prints
the machine and a markdown table (median / p95 ms per frame, encode ms, message size, jpeg error).

``graph RAW_BAG COMPRESSED_BAG SEQ_DIR OUT_DIR``: plays each bag through ``cnn-fct graph``'s node graph
(``image_transport:=compressed`` on segmentation, detection and tracker nodes for the compressed one), evaluates
each result and prints one JSON line per run. ``reencode SEQ_DIR OUT_DIR``: a copy of a sequence whose frames are
re-encoded as jpeg, for ``cnn-fct track`` (offline, the pixels a compressed topic delivers).

    .venv/bin/python tools/benchmarks/compressed_images.py decode ../shared/data/mot15/train/TUD-Stadtmitte
"""


from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import time
from pathlib import Path

import cv2
import numpy as np

from cnn_fct_tracker import ros_conversions as conv


def timed_ms(function, items, repeat: int) -> np.ndarray:
    """Return the milliseconds of ``function(item)`` for every item, ``repeat`` passes in a row."""
    times = []
    for _ in range(repeat):
        for item in items:
            started = time.perf_counter()
            function(item)
            times.append((time.perf_counter() - started) * 1e3)
    return np.asarray(times)


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown CPU"


def decode(args: argparse.Namespace) -> None:
    paths = sorted((args.sequence / "img1").iterdir())
    frames = [cv2.imread(str(p), cv2.IMREAD_COLOR) for p in paths]
    if not frames or any(f is None for f in frames):
        raise SystemExit(f"{args.sequence}/img1: no readable frames")
    print(f"{len(frames)} frames of {frames[0].shape[1]}x{frames[0].shape[0]} from {args.sequence}; {cpu_name()}, "
          f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} at start; OpenCV {cv2.__version__}, "
          f"cv2 threads {cv2.getNumThreads()}")
    print("\n| transport | decode ms median | decode ms p95 | encode ms median | kB per frame | mean abs error |")
    print("|---|---|---|---|---|---|")
    raw = [conv.numpy_to_image(f, "bgr8") for f in frames]
    decoded = timed_ms(conv.image_to_bgr, raw, args.repeat)
    print(f"| raw bgr8 | {np.median(decoded):.2f} | {np.percentile(decoded, 95):.2f} | "
          f"{np.median(timed_ms(lambda f: conv.numpy_to_image(f, 'bgr8'), frames, args.repeat)):.2f} | "
          f"{np.mean([len(m.data) for m in raw]) / 1e3:.0f} | 0 |")
    for codec, label in (("jpeg", f"jpeg q{args.quality}"), ("png", "png (level 3)")):
        messages = [conv.bgr_to_compressed(f, codec, args.quality) for f in frames]
        decoded = timed_ms(conv.compressed_image_to_bgr, messages, args.repeat)
        encoded = timed_ms(lambda f: conv.bgr_to_compressed(f, codec, args.quality), frames, args.repeat)
        error = np.mean([np.abs(conv.compressed_image_to_bgr(m).astype(np.int16) - f).mean()
                         for m, f in zip(messages, frames)])
        print(f"| {label} | {np.median(decoded):.2f} | {np.percentile(decoded, 95):.2f} | {np.median(encoded):.2f} | "
              f"{np.mean([len(m.data) for m in messages]) / 1e3:.0f} | {error:.2f} |")
    print(f"\nload average {os.getloadavg()[0]:.1f} at the end")


def reencode(args: argparse.Namespace) -> None:
    """Copy a sequence with every frame decoded and encoded again as jpeg of ``--quality``."""
    if args.out.exists():
        raise SystemExit(f"{args.out} exists already; not overwriting")
    shutil.copytree(args.sequence, args.out, ignore=shutil.ignore_patterns("img1"))
    (args.out / "img1").mkdir()
    for path in sorted((args.sequence / "img1").iterdir()):
        frame = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if frame is None:
            raise SystemExit(f"{path}: not a readable image")
        ok, data = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, args.quality])
        (args.out / "img1" / path.with_suffix(".jpg").name).write_bytes(data.tobytes())
    print(args.out)


def graph_runs(args: argparse.Namespace) -> None:
    from cnn_fct_tracker import graph
    from cnn_fct_tracker.bags import bag_topics
    from cnn_fct_tracker.core.data.evaluation import evaluate
    from cnn_fct_tracker.core.data.mot import MotSequence

    original = graph.bag_frame_stamps

    def frame_stamps(bag, topic):
        # Until graph.py knows the image transport (docs/compressed_images.md): the frames of a bag that has
        # only '<image_topic>/compressed' are that topic's.
        return original(bag, topic if topic in bag_topics(bag) else topic.rstrip("/") + "/compressed")

    graph.bag_frame_stamps = frame_stamps
    sequence = MotSequence(args.sequence)
    # kalman,fct,pso,memory as in make demo; a pairing cache deeper than the sequence, so that no frame loses its
    # image while the detector lags (runs would then differ by timing, not by transport)
    tracker = {"use_fct": "true", "fct.search": "pso", "use_memory": "true", "pairing_cache_size": "1000"}
    detector = {"backend": args.detector, **({"model_path": str(args.model.resolve())} if args.model else {})}
    for name in args.runs.split(","):
        raw = name.startswith("raw")
        transport = {} if raw else {"image_transport": "compressed"}
        out = args.out / name
        report, player = out / "tracker_report.json", out / "player.json"
        config = graph.GraphConfig(
            bag_path=args.raw if raw else args.compressed, output_path=out / f"{sequence.info.name}.txt",
            image_topic=args.image_topic, frame_rate=sequence.info.frame_rate, rate=args.rate, log_dir=out / "logs",
            node_parameters={"bag_player": {"publish_log_path": str(player)}, "segmentation_node": dict(transport),
                             "detection_node": {**detector, **transport},
                             "tracker_node": {**tracker, **transport, "report_path": str(report)}})
        out.mkdir(parents=True, exist_ok=True)
        run = graph.run_graph(config, graph.ros_environment(), timeout=900)
        metrics = evaluate([args.sequence], [config.output_path]).metrics[sequence.info.name]
        latency = graph.latency_summary(player, report, args.image_topic + ("" if raw else "/compressed"))
        print(json.dumps({"run": name, "frames": run.frames, "load_average": round(os.getloadavg()[0], 1),
                          **{k: round(metrics[k], 4) for k in ("HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW")},
                          **{k: latency["counters"].get(k) for k in ("undecodable_images", "unpaired_detections")},
                          **{k: v for k, v in latency.items() if k.startswith(("latency", "tracker_processing"))}}),
              flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(required=True)
    one = sub.add_parser("decode", help="decode cost per frame")
    one.add_argument("sequence", type=Path, help="MOTChallenge sequence folder (its img1 frames are used)")
    one.add_argument("--quality", type=int, default=95, help="jpeg quality (image_transport's default: 95)")
    one.add_argument("--repeat", type=int, default=3, help="passes over the frames")
    one.set_defaults(func=decode)
    two = sub.add_parser("reencode", help="a sequence copy with jpeg re-encoded frames")
    two.add_argument("sequence", type=Path)
    two.add_argument("out", type=Path)
    two.add_argument("--quality", type=int, default=95)
    two.set_defaults(func=reencode)
    three = sub.add_parser("graph", help="raw and compressed bags through the live graph, evaluated")
    three.add_argument("raw", type=Path, help="bag from cnn-fct mot2bag")
    three.add_argument("compressed", type=Path, help="bag from cnn-fct mot2bag --compressed")
    three.add_argument("sequence", type=Path, help="the sequence both bags were made from (ground truth)")
    three.add_argument("out", type=Path)
    three.add_argument("--runs", default="raw,compressed", help="comma list; names starting with raw play RAW_BAG")
    three.add_argument("--detector", default="public", help="detection_node backend")
    three.add_argument("--model", type=Path, default=None, help="its model_path (onnx: yolox_nano.onnx)")
    three.add_argument("--rate", type=float, default=0.5, help="playback speed")
    three.add_argument("--image-topic", default="/camera/image_raw")
    three.set_defaults(func=graph_runs)
    args = parser.parse_args()
    args.func(args)


if __name__ == "__main__":
    main()

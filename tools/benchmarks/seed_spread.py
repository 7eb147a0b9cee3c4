# SPDX-License-Identifier: Apache-2.0
"""The method's HOTA over tracker seeds: one detector's detections tracked with several ``TrackerConfig.seed``.

The tracker draws from its seed (FCT's random features, PSO's particles), so one run's HOTA is one sample. For
each sequence and detector the detections are computed once (``config/method.yaml``'s detection_node settings),
then the method's tracker (``core/runtime/method.py``, the store's OSNet) tracks them once per seed. Detectors:
``yolox`` (YOLOX-nano from the store, its own head) and ``svm`` (``cnn_svm_pretrained``: the store's, or per
sequence ``--svm SEQ=MODEL.npz``, e.g. a model trained without that sequence). Prints one JSON line per run, then
per sequence and detector the HOTA of every seed, mean and median::

    .venv/bin/python tools/benchmarks/seed_spread.py --shared ../shared --seq TUD-Stadtmitte --seq PETS09-S2L1 \
        --svm TUD-Stadtmitte=no_TUD.npz --svm PETS09-S2L1=no_PETS.npz --seeds 0,1,2,3,4 --out-dir seed_spread
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import platform
import statistics
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", type=Path, default=Path(os.environ.get("CNN_FCT_SHARED", REPO.parent / "shared")))
    parser.add_argument("--seq", action="append", required=True, help="a sequence of shared/data/mot15/train")
    parser.add_argument("--svm", action="append", default=[], metavar="SEQ=MODEL",
                        help="the cnn_svm_pretrained model for SEQ (default: the store's)")
    parser.add_argument("--seeds", default="0,1,2,3,4")
    parser.add_argument("--detectors", default="svm,yolox")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="a tracker parameter on top of the method's, e.g. score_scale=rank")
    parser.add_argument("--out-dir", type=Path, default=Path("seed_spread"))
    args = parser.parse_args(argv)
    if any("=" not in item for item in args.svm):
        parser.error(f"--svm takes SEQ=MODEL, got {next(i for i in args.svm if '=' not in i)!r}")
    models = dict(item.split("=", 1) for item in args.svm)
    try:
        seeds = [int(s) for s in args.seeds.split(",")]
    except ValueError:
        parser.error(f"--seeds takes integers separated by commas, got {args.seeds!r}")
    detectors = args.detectors.split(",")
    if not set(detectors) <= {"svm", "yolox"}:
        parser.error(f"--detectors takes svm and/or yolox, got {args.detectors!r}")
    from cnn_fct_tracker.core.config_io import tracker_config_from
    from cnn_fct_tracker.core.data.evaluation import evaluate
    from cnn_fct_tracker.core.data.mot import MotSequence, write_results
    from cnn_fct_tracker.core.detection.detection_routing import FrameDetector
    from cnn_fct_tracker.core.runtime.method import METHOD_COMPONENTS, METHOD_TRACKER, method_stages
    from cnn_fct_tracker.core.tracking.tracker import Tracker

    stages = method_stages()
    stages["tracker_node"] = tracker_config_from(None, METHOD_COMPONENTS, None,
                                                 [f"{k}={v}" for k, v in METHOD_TRACKER.items()] + args.set)
    summary = {}
    for name in args.seq:
        root = args.shared / "data" / "mot15" / "train" / name
        if not root.is_dir():
            print(f"seed_spread: {root} not found (--shared, --seq)", file=sys.stderr)
            return 2
        sequence = MotSequence(root)
        for detector in detectors:
            config = stages["detection_node"]
            if detector == "yolox":
                config = dataclasses.replace(config, backend="onnx", model_path="yolox_nano")
            elif name in models:
                config = dataclasses.replace(config, model_path=models[name])
            try:
                frame_detector = FrameDetector(config, None)
            except (ValueError, RuntimeError) as error:  # ModelLoadError is a RuntimeError: it names the file
                print(f"seed_spread: {detector} on {name}: {error}", file=sys.stderr)
                return 2
            detections = [frame_detector(image) for _, image in sequence.frames(1, sequence.info.length)]
            scores = []
            for seed in seeds:
                tracker = Tracker(dataclasses.replace(stages["tracker_node"], seed=seed),
                                  frame_rate=sequence.info.frame_rate)
                rows = [(frame, tracker.update(found, image=image))
                        for (frame, image), found in zip(sequence.frames(1, sequence.info.length), detections)]
                result = args.out_dir / f"{detector}_seed{seed}" / f"{name}.txt"
                result.parent.mkdir(parents=True, exist_ok=True)
                write_results(result, rows)
                metrics = evaluate([root], [result]).metrics[name]
                scores.append(round(metrics["HOTA"] * 100, 2))
                print(json.dumps({"seq": name, "detector": detector, "model": config.model_path, "seed": seed,
                                  "HOTA": scores[-1], "DetA": round(metrics["DetA"] * 100, 2),
                                  "AssA": round(metrics["AssA"] * 100, 2), "IDSW": int(metrics["IDSW"])}), flush=True)
            summary[f"{name} {detector}"] = {"HOTA": scores, "mean": round(statistics.mean(scores), 2),
                                             "median": round(statistics.median(scores), 2)}
    print(json.dumps({"command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]),
                      "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
                      "seeds": seeds, "summary": summary}, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())

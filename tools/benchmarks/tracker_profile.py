# SPDX-License-Identifier: Apache-2.0
"""Where the full tracker's time goes per frame, offline (no ROS): per-stage timers on YOLOX-nano detections.

The full tracker (FCT + PSO + memory + OSNet x0.25, one inference thread) on a MOTChallenge sequence of
../shared with YOLOX-nano detections (computed once into ``OUT_DIR/SEQ_yolox.txt``). Every stage hook, the
tracker's phases and the re-ID network call are wrapped in a timer; prints the tracker's median ms/frame, the
mean ms/frame of each part and the md5 of the result file (equal md5 = byte-identical tracks)::

    .venv/bin/python tools/benchmarks/tracker_profile.py --seq TUD-Stadtmitte \
        [--set embedding.input_height=192 --set embedding.input_width=96]

``--preset method`` profiles what ``config/method.yaml`` runs instead: the store's CNN + SVM detections
(``cnn_svm_pretrained``, computed once into ``OUT_DIR/SEQ_method.txt``) and the method's tracker (OSNet from the
store at 192x96); ``--set`` still applies on top.
"""

from __future__ import annotations

import argparse
import collections
import functools
import hashlib
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
HOOKS = ("prepare", "pair_costs", "after_pass", "learn", "recover", "on_lost", "identify", "on_birth", "end_frame",
         "catch_up")


def timed(function, totals: dict, key: str):
    """Wrap ``function`` so that its wall time (s) is added to ``totals[key]``."""
    @functools.wraps(function)
    def wrapper(*args, **kwargs):
        start = time.perf_counter()
        try:
            return function(*args, **kwargs)
        finally:
            totals[key] += time.perf_counter() - start
    return wrapper


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", type=Path, default=Path(os.environ.get("CNN_FCT_SHARED", REPO.parent / "shared")))
    parser.add_argument("--seq", default="TUD-Stadtmitte", help="a sequence of shared/data/mot15/train")
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE", help="a tracker parameter")
    parser.add_argument("--out-dir", type=Path, default=Path("profile_output"))
    parser.add_argument("--preset", choices=("yolox", "method"), default="yolox",
                        help="yolox: YOLOX-nano detections and OSNet from --shared; method: config/method.yaml's "
                             "detector and tracker on the store's models")
    parser.add_argument("--defer-learning", action="store_true",
                        help="Tracker.defer_learning (the FCT updates at the next frame's start; same md5 expected)")
    args = parser.parse_args(argv)
    models = args.shared / "models"
    seq_dir = args.shared / "data" / "mot15" / "train" / args.seq
    for path in (models / "yolox_nano.onnx", models / "osnet_x0_25_msmt17.onnx", seq_dir):
        if not path.exists():
            print(f"tracker_profile: {path} not found (--shared)", file=sys.stderr)
            return 2
    from cnn_fct_lab.benchmark import FULL, with_overrides, write_detections, write_results

    from cnn_fct_tracker.core.data.mot import MotSequence, SequenceWithDetections
    from cnn_fct_tracker.core.detection.detection_routing import FrameDetector
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig, create_detector
    from cnn_fct_tracker.core.model_store import resolve_model
    from cnn_fct_tracker.core.runtime.method import method_stages
    from cnn_fct_tracker.core.runtime.pipeline import track_sequence
    from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig

    method = method_stages() if args.preset == "method" else None
    overrides = {} if method else {**FULL, "embedding.backend": "onnx", "embedding.threads": 1,
                                   "embedding.model_path": str(models / "osnet_x0_25_msmt17.onnx")}
    for item in args.set:
        name, sep, value = item.partition("=")
        if not sep:
            print(f"tracker_profile: --set {item!r} is not NAME=VALUE", file=sys.stderr)
            return 2
        overrides[name] = value  # converted (and checked, naming the field) by the config's own coercion
    try:
        config = with_overrides(method["tracker_node"] if method else TrackerConfig(), overrides)
    except ValueError as error:
        print(f"tracker_profile: {error}", file=sys.stderr)
        return 2
    args.out_dir.mkdir(parents=True, exist_ok=True)
    detector_config = method["detection_node"] if method else DetectorConfig(
        backend="onnx", model_path=str(models / "yolox_nano.onnx"))
    # The cache is named by the detector's settings and its model file's bytes: a retrained store model or another
    # letterbox computes the detections again instead of profiling the tracker on a stale file.
    model_file = resolve_model(detector_config.model_path)
    key = hashlib.sha256(repr(detector_config).encode() + (model_file.read_bytes() if model_file.is_file() else b""))
    detections = args.out_dir / f"{args.seq}_{args.preset}_{key.hexdigest()[:12]}.txt"
    if not detections.is_file():
        sequence = MotSequence(seq_dir)
        if method:  # FrameDetector resolves the store name, as detection_node does
            detect = FrameDetector(detector_config)
        else:
            detect = create_detector(detector_config).detect
        frames = sequence.frames(1, sequence.info.length)
        write_detections(detections, [(f, detect(image)) for f, image in frames])
    totals: dict[str, float] = collections.defaultdict(float)
    build = Tracker._build

    def build_timed(tracker: Tracker, *build_args, **kwargs) -> None:
        build(tracker, *build_args, **kwargs)
        if args.defer_learning:
            tracker.defer_learning = True
        for stage in tracker.stages:
            for hook in HOOKS:  # catch_up: only the stages that defer their learning (FCT) have it
                if callable(getattr(stage, hook, None)):
                    setattr(stage, hook, timed(getattr(stage, hook), totals, f"{stage.name}.{hook}"))
            session = getattr(getattr(stage, "embedder", None), "session", None)
            if session is not None:
                stage.embedder.embed = timed(stage.embedder.embed, totals, "cnn: crops + network")
                stage.embedder.session = _TimedSession(session, totals)
        for phase in ("_associate", "_update", "_prune", "_spawn"):
            setattr(tracker, phase, timed(getattr(tracker, phase), totals, f"tracker.{phase[1:]}"))

    Tracker._build = build_timed
    try:
        run = track_sequence(SequenceWithDetections(seq_dir, detections), config)
    finally:
        Tracker._build = build
    result = args.out_dir / f"{args.seq}.txt"
    write_results(result, run.rows)
    import numpy as np

    frames = len(run.rows)
    print(f"{args.seq} {' '.join(args.set) or 'defaults'}: {frames} frames, tracker median "
          f"{np.median(run.tracker_ms):.1f} ms/frame (mean {np.mean(run.tracker_ms):.1f}, p95 "
          f"{np.percentile(run.tracker_ms, 95):.1f}, max {np.max(run.tracker_ms):.1f}), result md5 "
          f"{hashlib.md5(result.read_bytes()).hexdigest()}")
    for key, seconds in sorted(totals.items(), key=lambda item: -item[1]):
        if seconds * 1e3 / frames >= 0.05:
            print(f"  {key:28s} {seconds * 1e3 / frames:6.2f} ms/frame")
    return 0


class _TimedSession:
    """An onnxruntime session whose ``run`` is timed (the network alone, without crops and preprocessing)."""

    def __init__(self, session, totals: dict) -> None:
        self._session = session
        self.run = timed(session.run, totals, "cnn: network (session.run)")

    def __getattr__(self, name: str):
        return getattr(self._session, name)


if __name__ == "__main__":
    sys.exit(main())

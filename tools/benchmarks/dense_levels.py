# SPDX-License-Identifier: Apache-2.0
"""The dense CNN + SVM's cost per pyramid level, and its whole call with and without a height range.

Renders a synthetic scene (the demo's by default), then times on its frames, one onnxruntime session of one
thread: the network on each pyramid level of the model, and ``DenseCnnSvmDetector.detect`` with the whole
pyramid and with ``min_object_height`` / ``max_object_height`` (default: the scene's people heights,
``synth.person_heights``). Prints a JSON report (machine, command, medians)::

    .venv/bin/python tools/benchmarks/dense_levels.py [--model PATH] [--seed 0] [--frames 30] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--model", type=Path, default=None, help="a cnn_svm_dense .npz (default: the store's "
                                                                 "cnn_svm_synthetic)")
    parser.add_argument("--seed", type=int, default=0, help="synthetic scene seed (0: the demo's)")
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--heights", type=float, nargs=2, default=None, metavar=("MIN", "MAX"),
                        help="the range to time (default: the scene's people heights)")
    parser.add_argument("--out", type=Path, default=None, help="also write the report here")
    args = parser.parse_args(argv)
    if not 1 <= args.frames <= 1000:
        parser.error(f"--frames must be 1..1000, got {args.frames}")
    if args.heights and not 0 <= args.heights[0] <= args.heights[1] <= 2:
        parser.error(f"--heights takes MIN MAX with 0 <= MIN <= MAX <= 2, got {args.heights}")
    from cnn_fct_tracker.core import model_store
    from cnn_fct_tracker.core.data.mot import MotSequence
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate, person_heights
    from cnn_fct_tracker.core.detection import dense_detector as dd
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig, create_detector

    model_path = args.model or model_store.trained_path("cnn_svm_synthetic")
    if args.model is None and not Path(model_path).is_file():
        print(f"dense_levels: {model_path} not found (make demo trains it, or pass --model)", file=sys.stderr)
        return 2
    scene = SynthConfig(seed=args.seed, num_frames=args.frames)
    heights = tuple(args.heights) if args.heights else person_heights(scene)
    with tempfile.TemporaryDirectory(prefix="dense-levels-") as work:
        frames = [image for _, image in MotSequence(generate(scene, Path(work))).frames()]
    try:
        model = dd.DenseModel.load(model_path)
    except RuntimeError as error:  # ModelLoadError: naming the file and the field
        print(f"dense_levels: {error}", file=sys.stderr)
        return 2
    height, width = frames[0].shape[:2]
    scales = dd.pyramid_scales(height, width, model.min_height, model.max_height, model.scale_step)
    scorer = dd.DenseScorer(model, threads=1)
    scorer.prepare()
    session = scorer._sessions[0]
    per_level = np.zeros((len(frames), len(scales)))
    for row, image in enumerate(frames):
        for column, level in enumerate(dd.pyramid_levels(image, scales)):
            tensor = dd.to_input(level)
            started = time.perf_counter()
            session.run(None, {"level": tensor})
            per_level[row, column] = (time.perf_counter() - started) * 1e3
    calls = {}
    for label, (low, high) in (("whole pyramid", (0.0, 0.0)), ("height range", heights)):
        detector = create_detector(DetectorConfig(backend="cnn_svm_dense", model_path=str(model_path), threads=1,
                                                  min_object_height=low, max_object_height=high))
        times = []
        for image in frames:
            started = time.perf_counter()
            detector.detect(image)
            times.append((time.perf_counter() - started) * 1e3)
        calls[label] = round(float(np.median(times)), 2)
    report = {
        "command": " ".join([Path(sys.argv[0]).name, *(argv if argv is not None else sys.argv[1:])]),
        "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
        "load_average": round(os.getloadavg()[0], 2), "model": str(model_path), "frames": len(frames),
        "levels": [{"scale": round(s, 4), "people_height": round(dd.WINDOW[0] / s / height, 4),
                    "network_ms_median": round(float(np.median(per_level[:, i])), 2)} for i, s in enumerate(scales)],
        "heights": list(heights), "levels_kept": dd.levels_for_heights(scales, height, model.scale_step, *heights),
        "detect_ms_median": calls}
    text = json.dumps(report, indent=2)
    print(text)
    if args.out is not None:
        args.out.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())

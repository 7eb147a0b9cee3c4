# SPDX-License-Identifier: Apache-2.0
"""The CNN appearance's cost and worth at the re-ID network's crop size (``embedding.input_height/width``).

The full tracker (FCT + PSO + memory + OSNet x0.25) on PETS09-S2L1 and TUD-Stadtmitte with YOLOX-nano detections,
the re-ID network at the file's 256x128 and at smaller crops, at the default crop budget and with the network on
every detection. Writes the section of docs/benchmark_report.md between its markers::

    .venv/bin/python tools/benchmarks/reid_input_size.py --shared ../shared --out-dir reid_size_output
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
START, END = "<!-- reid-input-size:start -->", "<!-- reid-input-size:end -->"
#: label -> embedding overrides on top of the full tracker
VARIANTS = {
    "256x128 (the file's), refresh 5": {},
    "192x96, refresh 5": {"embedding.input_height": 192, "embedding.input_width": 96},
    "192x96, refresh 10": {"embedding.input_height": 192, "embedding.input_width": 96,
                           "embedding.refresh_interval": 10},
    "128x64, refresh 5": {"embedding.input_height": 128, "embedding.input_width": 64},
    "256x128, every detection": {"embedding.refresh_interval": 1, "embedding.max_crops_per_frame": 0},
    "192x96, every detection": {"embedding.input_height": 192, "embedding.input_width": 96,
                                "embedding.refresh_interval": 1, "embedding.max_crops_per_frame": 0},
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--shared", type=Path, default=Path(os.environ.get("CNN_FCT_SHARED", REPO.parent / "shared")))
    parser.add_argument("--out-dir", type=Path, default=Path("reid_size_output"))
    parser.add_argument("--report", type=Path, default=REPO / "docs" / "benchmark_report.md")
    args = parser.parse_args(argv)
    models = args.shared / "models"
    yolox, reid = models / "yolox_nano.onnx", models / "osnet_x0_25_msmt17.onnx"
    for path in (yolox, reid):
        if not path.is_file():
            print(f"reid_input_size: {path} not found (--shared)", file=sys.stderr)
            return 2
    from cnn_fct_lab.benchmark import FULL, MOT15, run_ours, with_overrides, write_detections

    from cnn_fct_tracker.core.data.evaluation import COMBINED, evaluate
    from cnn_fct_tracker.core.data.mot import MotSequence, SequenceWithDetections
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig, create_detector
    from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

    args.out_dir.mkdir(parents=True, exist_ok=True)
    sequences = []
    for name in MOT15:
        seq_dir = args.shared / "data" / "mot15" / "train" / name
        detections = args.out_dir / f"{name}_yolox.txt"
        if not detections.is_file():
            sequence = MotSequence(seq_dir)
            detector = create_detector(DetectorConfig(backend="onnx", model_path=str(yolox)))
            frames = sequence.frames(1, sequence.info.length)
            write_detections(detections, [(f, detector.detect(image)) for f, image in frames])
        sequences.append((name, seq_dir, detections))
    rows = ["| re-ID crop size, budget | HOTA | IDF1 | IDSW | per sequence HOTA (PETS / TUD) | "
            "tracker ms/frame median (PETS / TUD) |", "|---|---|---|---|---|---|"]
    started = time.time()
    for label, overrides in VARIANTS.items():
        config = with_overrides(TrackerConfig(), {**FULL, "embedding.backend": "onnx",
                                                  "embedding.model_path": str(reid), "embedding.threads": 1,
                                                  **overrides})
        files, ms = [], []
        for name, seq_dir, detections in sequences:
            result = args.out_dir / "".join(c if c.isalnum() else "_" for c in label) / f"{name}.txt"
            ms.append(run_ours(SequenceWithDetections(seq_dir, detections), config, result, None)["tracker_ms_median"])
            files.append(result)
        metrics = evaluate([seq_dir for _, seq_dir, _ in sequences], files).metrics
        both = metrics[COMBINED]
        per = " / ".join(f"{metrics[name]['HOTA'] * 100:.1f}" for name, _, _ in sequences)
        rows.append(f"| {label} | {both['HOTA'] * 100:.1f} | {both['IDF1'] * 100:.1f} | {int(both['IDSW'])} | {per} | "
                    f"{ms[0]:.1f} / {ms[1]:.1f} |")
        print(rows[-1], flush=True)
    section = "\n".join([
        START, "### The CNN appearance at smaller crops (`embedding.input_height` / `input_width`)", "",
        "Full tracker (FCT + PSO + memory + OSNet x0.25, one inference thread), YOLOX-nano detections, PETS09-S2L1 + "
        "TUD-Stadtmitte combined. The network is fully convolutional, so it runs at any crop size; the ONNX file's "
        "declared input is rewritten in memory (`core/detection/onnx_input.py`). These are the only two image "
        "sequences with ground truth here: read the rows as a cost/quality trade-off, not as a tuned "
        "default (the default stays the "
        "file's size).", "", *rows, "",
        f"Command: `.venv/bin/python tools/benchmarks/reid_input_size.py --shared {args.shared}` "
        f"({time.time() - started:.0f} s; {platform.processor() or platform.machine()}, {os.cpu_count()} cores, "
        f"load average {os.getloadavg()[0]:.1f} at the end; times are medians on a shared machine).", END])
    text = args.report.read_text() if args.report.is_file() else ""
    if START in text and END in text:
        text = text[:text.index(START)] + section + text[text.index(END) + len(END):]
    else:
        text = text.rstrip("\n") + "\n\n" + section + "\n"
    args.report.write_text(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Run the peer trackers on a sequence's detections and write MOTChallenge result files.

Runs in the bench environment (``make bench`` creates ``.venv-bench`` with boxmot and trackers,
which need their own torch/torchvision/opencv); imports only this repository's data layer.
Peers run with their documented defaults, fed exactly the detections our tracker gets.

    python benchmarks/run_peers.py SEQ_DIR OUT_DIR [--detections det.txt] [--peers a,b]
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from cnn_fct_tracker.core.detections import TrackOutputs  # noqa: E402
from cnn_fct_tracker.core.mot import MotSequence, load_detections, write_results  # noqa: E402

PEERS = ("boxmot_bytetrack", "boxmot_ocsort", "trackers_sort", "trackers_bytetrack", "trackers_ocsort")


def make_peer(name: str, frame_rate: float):
    if name == "boxmot_bytetrack":
        from boxmot import ByteTrack
        return ByteTrack(frame_rate=int(round(frame_rate)))
    if name == "boxmot_ocsort":
        from boxmot import OcSort
        return OcSort()
    import trackers
    if name == "trackers_sort":
        return trackers.SORTTracker(frame_rate=frame_rate)
    if name == "trackers_bytetrack":
        return trackers.ByteTrackTracker(frame_rate=frame_rate)
    if name == "trackers_ocsort":
        return trackers.OCSORTTracker(frame_rate=frame_rate)
    raise ValueError(f"unknown peer {name!r}; choose from {PEERS}")


def step(name: str, tracker, boxes_tlwh: np.ndarray, scores: np.ndarray, image: np.ndarray) -> TrackOutputs:
    xyxy = np.concatenate([boxes_tlwh[:, :2], boxes_tlwh[:, :2] + boxes_tlwh[:, 2:]], axis=1)
    if name.startswith("boxmot"):
        dets = np.concatenate([xyxy, scores[:, None], np.zeros((len(scores), 1))], axis=1) \
            if len(scores) else np.zeros((0, 6))
        out = np.asarray(tracker.update(dets, image)).reshape(-1, 8)
        ids, boxes, conf = out[:, 4].astype(np.int64), out[:, :4], out[:, 5]
    else:
        import supervision as sv
        detections = sv.Detections(xyxy=xyxy.astype(np.float32), confidence=scores.astype(np.float32),
                                   class_id=np.zeros(len(scores), dtype=int))
        result = tracker.update(detections)
        keep = result.tracker_id >= 0
        ids, boxes = result.tracker_id[keep].astype(np.int64), result.xyxy[keep].astype(np.float64)
        conf = result.confidence[keep] if result.confidence is not None else np.ones(int(keep.sum()))
    tlwh = np.concatenate([boxes[:, :2], boxes[:, 2:] - boxes[:, :2]], axis=1)
    return TrackOutputs(ids, tlwh, np.asarray(conf, np.float64), np.zeros(len(ids), np.int64))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequence", type=Path)
    parser.add_argument("out_dir", type=Path, help="writes OUT_DIR/<peer>/<sequence>.txt")
    parser.add_argument("--detections", type=Path, default=None, help="det.txt to use (default: the sequence's)")
    parser.add_argument("--peers", default=",".join(PEERS))
    parser.add_argument("--max-frames", type=int, default=None)
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    sequence = MotSequence(args.sequence)
    table = load_detections(args.detections or sequence.det_path)
    last = sequence.info.length if args.max_frames is None else min(args.max_frames, sequence.info.length)
    blank = np.zeros((sequence.info.height, sequence.info.width, 3), np.uint8)  # peers here never look at pixels
    timings = {}
    for name in args.peers.split(","):
        tracker = make_peer(name, sequence.info.frame_rate)
        rows, ms = [], []
        for frame_index in range(1, last + 1):
            frame = table.frame(frame_index)
            start = time.perf_counter()
            rows.append((frame_index, step(name, tracker, frame.boxes_tlwh, frame.scores, blank)))
            ms.append((time.perf_counter() - start) * 1e3)
        write_results(args.out_dir / name / f"{sequence.name}.txt", rows)
        timings[name] = float(np.median(ms))
    print(json.dumps({"sequence": sequence.name, "median_ms_per_frame": timings}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

# SPDX-License-Identifier: Apache-2.0
"""Run the peer trackers on a sequence's detections and write MOTChallenge result files.

Runs in the bench environment (``make bench`` creates ``.venv-bench`` with boxmot and trackers,
which need their own torch/torchvision/opencv); imports only this repository's data layer.
Peers run with their documented defaults, fed exactly the detections our tracker gets.

    python tools/benchmarks/run_peers.py SEQ_DIR OUT_DIR [--detections det.txt] [--peers a,b] [--reid-weights W.onnx]
    python tools/benchmarks/run_peers.py --scale det_10.npz det_50.npz ... [--peers a,b] [--warmup 10]
    python tools/benchmarks/run_peers.py --scale-serve [--peers a,b]   # paths on stdin, JSON lines on stdout

The second form is the scale curve of ``cnn-fct bench`` (``tools/cnn_fct_lab/scale_bench.py`` writes
the ``.npz`` files): it times only each peer's update call, on inputs built before the clock
starts, the first ``--warmup`` frames excluded, and prints one JSON line. A peer that fails to
import or to run is reported with its error instead of timings.

``--reid-weights`` adds the boxmot trackers that look at the images (:data:`REID_PEERS`: BoT-SORT with
its camera-motion compensation, Hybrid-SORT, Deep OC-SORT, StrongSORT, BoostTrack), each with that
re-ID network (ONNX, CPU, full precision; ``onnxruntime`` in the bench venv) and otherwise its
constructor's defaults. BoostTrack's constructor leaves appearance off (``use_embeddings=False``,
where boxmot's own ``boosttrack.yaml`` default is on), so it is the one peer given an extra
argument, ``use_embeddings=True``: without it the re-ID network would never run. These peers get
each frame's real image and embed their crops inside ``update``, so their ms/frame includes the
re-ID network; image decoding is outside the clock.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from cnn_fct_tracker.core.data.mot import MotSequence, load_detections, write_results  # noqa: E402
from cnn_fct_tracker.core.detections import TrackOutputs  # noqa: E402

PEERS = ("boxmot_bytetrack", "boxmot_ocsort", "trackers_sort", "trackers_bytetrack", "trackers_ocsort")
#: Peers that look at the images (re-ID network, and for some camera-motion compensation); need ``--reid-weights``.
REID_PEERS = ("boxmot_botsort", "boxmot_hybridsort", "boxmot_deepocsort", "boxmot_strongsort", "boxmot_boosttrack")


def _make_reid_peer(name: str, frame_rate: float, reid_weights: Path | None):
    """Build one of :data:`REID_PEERS` on the CPU with the re-ID network ``reid_weights``."""
    if reid_weights is None:
        raise ValueError(f"{name} needs a re-ID network (--reid-weights)")
    if not Path(reid_weights).is_file():
        raise FileNotFoundError(f"re-ID weights {reid_weights} not found")
    import boxmot

    reid = {"reid_weights": Path(reid_weights), "device": "cpu", "half": False}
    if name == "boxmot_botsort":
        return boxmot.BotSort(frame_rate=int(round(frame_rate)), **reid)
    if name == "boxmot_hybridsort":
        return boxmot.HybridSort(**reid)
    if name == "boxmot_deepocsort":
        return boxmot.DeepOcSort(**reid)
    if name == "boxmot_strongsort":
        return boxmot.StrongSort(**reid)
    return boxmot.BoostTrack(use_embeddings=True, **reid)  # the constructor's default would skip re-ID


def make_peer(name: str, frame_rate: float, reid_weights: Path | None = None):
    """Build peer ``name`` with its defaults; the :data:`REID_PEERS` need ``reid_weights``."""
    if name not in PEERS + REID_PEERS:
        raise ValueError(f"unknown peer {name!r}; choose from {PEERS + REID_PEERS}")
    if name == "boxmot_bytetrack":
        from boxmot import ByteTrack
        return ByteTrack(frame_rate=int(round(frame_rate)))
    if name == "boxmot_ocsort":
        from boxmot import OcSort
        return OcSort()
    if name in REID_PEERS:
        return _make_reid_peer(name, frame_rate, reid_weights)
    import trackers
    if name == "trackers_sort":
        return trackers.SORTTracker(frame_rate=frame_rate)
    if name == "trackers_bytetrack":
        return trackers.ByteTrackTracker(frame_rate=frame_rate)
    return trackers.OCSORTTracker(frame_rate=frame_rate)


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


def _scale_inputs(name: str, boxes_tlwh: np.ndarray, scores: np.ndarray):
    """Build a peer's native input for one frame (outside the timed call)."""
    xyxy = np.concatenate([boxes_tlwh[:, :2], boxes_tlwh[:, :2] + boxes_tlwh[:, 2:]], axis=1)
    if name.startswith("boxmot"):
        return np.concatenate([xyxy, scores[:, None], np.zeros((len(scores), 1))], axis=1) \
            if len(scores) else np.zeros((0, 6))
    import supervision as sv
    return sv.Detections(xyxy=xyxy.astype(np.float32), confidence=scores.astype(np.float32),
                         class_id=np.zeros(len(scores), dtype=int))


def _reported(name: str, out) -> int:
    if name.startswith("boxmot"):
        return int(np.asarray(out).reshape(-1, 8).shape[0])
    return int(np.sum(out.tracker_id >= 0)) if out.tracker_id is not None else 0


def time_scale(name: str, path: Path, warmup: int) -> dict:
    """Median ms of one peer's update over a scale stream's frames after ``warmup``."""
    with np.load(path) as data:
        boxes, scores, offsets = data["boxes_tlwh"], data["scores"], data["offsets"]
        frame_rate = float(data["frame_rate"])
    inputs = [_scale_inputs(name, boxes[a:b], scores[a:b]) for a, b in zip(offsets[:-1], offsets[1:])]
    tracker = make_peer(name, frame_rate)
    boxmot = name.startswith("boxmot")
    ms, reported = [], 0
    for k, frame in enumerate(inputs):
        start = time.perf_counter()
        out = tracker.update(frame, None) if boxmot else tracker.update(frame)
        elapsed = (time.perf_counter() - start) * 1e3
        if k >= warmup:
            ms.append(elapsed)
        reported = _reported(name, out)
    return {"ms_median": float(np.median(ms)), "frames_timed": len(ms), "tracks_last_frame": reported}


def _environment() -> dict:
    import platform
    from importlib import metadata

    packages = {}
    for package in ("boxmot", "trackers", "supervision", "torch"):
        try:
            packages[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            packages[package] = "not installed"
    return {"python": platform.python_version(), "numpy": np.__version__, "packages": packages}


def _time_all(files: list[Path], peers: list[str], warmup: int) -> dict[str, dict]:
    results: dict[str, dict] = {str(path): {} for path in files}
    for name in peers:
        for path in files:
            try:
                results[str(path)][name] = time_scale(name, path, warmup)
            except Exception as error:  # noqa: BLE001 - a peer that cannot run is reported, not fatal
                results[str(path)][name] = {"error": f"{type(error).__name__}: {error}"[:300]}
    return results


def main_scale(files: list[Path], peers: list[str], warmup: int) -> int:
    """Time every peer on every file; one JSON line ``{"scale": {file: {peer: ...}}, "environment": ...}``."""
    print(json.dumps({"scale": _time_all(files, peers, warmup), "environment": _environment()}))
    return 0


def serve_scale(peers: list[str], warmup: int) -> int:
    """Answer each ``.npz`` path read from stdin with one JSON line as :func:`main_scale` prints; stop at EOF.

    One process for a whole alternating run, so the imports (torch) are paid once and the peers can
    be timed right after ours on each object count.
    """
    environment = _environment()
    for line in sys.stdin:
        path = line.strip()
        if path:
            print(json.dumps({"scale": _time_all([Path(path)], peers, warmup), "environment": environment}),
                  flush=True)
    return 0


def run_sequence(name: str, sequence: MotSequence, table, last: int, reid_weights: Path | None = None
                 ) -> tuple[list[tuple[int, TrackOutputs]], list[float]]:
    """Track frames 1 .. ``last`` with peer ``name``; return the result rows and each frame's ms.

    The :data:`REID_PEERS` get each frame's image, read before the clock starts; the others never
    look at pixels and get one blank frame.
    """
    tracker = make_peer(name, sequence.info.frame_rate, reid_weights)
    if name in REID_PEERS:
        images = sequence.frames(1, last)
    else:
        blank = np.zeros((sequence.info.height, sequence.info.width, 3), np.uint8)
        images = ((k, blank) for k in range(1, last + 1))
    rows, ms = [], []
    for frame_index, image in images:
        frame = table.frame(frame_index)
        start = time.perf_counter()
        rows.append((frame_index, step(name, tracker, frame.boxes_tlwh, frame.scores, image)))
        ms.append((time.perf_counter() - start) * 1e3)
    return rows, ms


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("sequence", type=Path, nargs="?")
    parser.add_argument("out_dir", type=Path, nargs="?", help="writes OUT_DIR/<peer>/<sequence>.txt")
    parser.add_argument("--detections", type=Path, default=None, help="det.txt to use (default: the sequence's)")
    parser.add_argument("--peers", default=None,
                        help=f"comma list (default: {','.join(PEERS)}; "
                             f"with --reid-weights also {','.join(REID_PEERS)})")
    parser.add_argument("--reid-weights", type=Path, default=None, metavar="PATH",
                        help="re-ID network (ONNX) for the peers that look at the images; they run only with it")
    parser.add_argument("--max-frames", type=int, default=None)
    parser.add_argument("--scale", type=Path, nargs="+", default=None, metavar="NPZ",
                        help="time the peers on these scale-curve detection files instead")
    parser.add_argument("--scale-serve", action="store_true",
                        help="scale mode, one file path per stdin line, one JSON line per answer")
    parser.add_argument("--warmup", type=int, default=10, help="scale mode: frames not timed at the start")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")
    scale_peers = args.peers.split(",") if args.peers else list(PEERS)
    if args.scale_serve:
        return serve_scale(scale_peers, args.warmup)
    if args.scale:
        return main_scale(args.scale, scale_peers, args.warmup)
    if args.sequence is None or args.out_dir is None:
        parser.error("SEQ_DIR and OUT_DIR are required (or --scale)")
    sequence = MotSequence(args.sequence)
    table = load_detections(args.detections or sequence.det_path)
    last = sequence.info.length if args.max_frames is None else min(args.max_frames, sequence.info.length)
    peers = args.peers.split(",") if args.peers else list(PEERS) + (list(REID_PEERS) if args.reid_weights else [])
    timings, errors = {}, {}
    for name in peers:
        try:
            rows, ms = run_sequence(name, sequence, table, last, args.reid_weights)
        except Exception as error:  # noqa: BLE001 - a peer that cannot run is reported, not fatal
            errors[name] = f"{type(error).__name__}: {error}"[:300]
            continue
        write_results(args.out_dir / name / f"{sequence.name}.txt", rows)
        timings[name] = float(np.median(ms))
    print(json.dumps({"sequence": sequence.name, "median_ms_per_frame": timings, "errors": errors}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

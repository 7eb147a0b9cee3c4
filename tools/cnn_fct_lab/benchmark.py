# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab bench``: our tracker against ByteTrack, OC-SORT and SORT on the same detections.

Also the component ablation, detector quality, speed, the tracker scale curve (10 to 1000
objects, :mod:`cnn_fct_lab.scale_bench`), camera-motion compensation on synthetic
moving-camera scenes and the defaults against the cross-validated best per detector
(:mod:`cnn_fct_lab.per_detector`); writes ``report.md`` and ``report.json``. ``--only``
runs a subset of :data:`SECTIONS`, e.g. ``cnn-fct-lab bench --only scale`` for the scale curve alone.

Peers run in a separate Python environment (``make bench`` creates ``.venv-bench``) through
``tools/benchmarks/run_peers.py``, because they bring their own torch/torchvision/opencv. Every
tracker reads the same detection files; evaluation is TrackEval for all.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Callable

import numpy as np

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.data.detection_metrics import centre_rmse, detection_quality
from cnn_fct_tracker.core.data.evaluation import COMBINED, evaluate
from cnn_fct_tracker.core.data.mot import (
    MotSequence,
    SequenceWithDetections,
    atomic_write_text,
    load_results,
    write_results,
)
from cnn_fct_tracker.core.detection.detection_routing import FrameDetector
from cnn_fct_tracker.core.detection.detectors import DetectorConfig, ModelLoadError, create_detector
from cnn_fct_tracker.core.detection.segmentation import Segmenter
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.runtime.pipeline import track_sequence
from cnn_fct_tracker.core.tracking.camera_motion import CameraMotionConfig, CameraMotionEstimator
from cnn_fct_tracker.core.tracking.fct import FctConfig
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig
from cnn_fct_tracker.progress import progress
from cnn_fct_tracker.run_outputs import claim_output_dir

from .per_detector import DEFAULT_BUDGET, DEFAULT_SEED, per_detector
from .scale_bench import machine_info, run_scale

LOGGER = logging.getLogger(__name__)
REPO = Path(__file__).resolve().parents[2]
MOT17 = ("MOT17-02-FRCNN", "MOT17-04-FRCNN", "MOT17-05-FRCNN", "MOT17-09-FRCNN", "MOT17-11-FRCNN")
MOT15 = ("PETS09-S2L1", "TUD-Stadtmitte")
PEERS = ("boxmot_bytetrack", "boxmot_ocsort", "trackers_sort", "trackers_bytetrack", "trackers_ocsort")
FULL = {"use_fct": True, "fct.search": "pso", "use_memory": True, "use_cnn": True}
ABLATION = {"skeleton": {}, "+fct": {"use_fct": True}, "+fct+pso": {"use_fct": True, "fct.search": "pso"},
            "+fct+pso+memory": {"use_fct": True, "fct.search": "pso", "use_memory": True},
            "+cnn": {"use_cnn": True},
            "+cnn, literal crop pair (momentum 0)": {"use_cnn": True, "embedding.momentum": 0.0},
            "full (+fct+pso+memory+cnn)": FULL,
            "full, CNN on every detection": {**FULL, "embedding.refresh_interval": 1,
                                             "embedding.max_crops_per_frame": 0}}
MOTION_ONLY = {"use_fct": False, "use_memory": False, "use_cnn": False}
NEEDS_CNN = {name for name, overrides in ABLATION.items() if overrides.get("use_cnn")}
TABLE_METRICS = ("HOTA", "DetA", "AssA", "MOTA", "IDF1", "IDSW", "FP", "FN")
#: The parts of the report, in order (``cnn-fct-lab bench --only scale,speed`` runs a subset).
SECTIONS = ("mot17", "mot15", "cv", "per_detector", "images", "detectors", "speed", "pso", "scale", "cmc")
#: The order the sections run in, and appear in the report.
RUN_ORDER = ("mot17", "mot15", "cv", "per_detector", "images", "detectors", "speed", "pso", "cmc", "scale")
#: The ``cmc`` section: each variant without and with camera-motion compensation, on moving-camera scenes.
CMC_ABLATION = {"skeleton": {}, "+consensus shift": {"consensus_shift": True}, "+cmc": {"use_cmc": True},
                "+fct+pso+memory": ABLATION["+fct+pso+memory"],
                "+fct+pso+memory+consensus shift": {**ABLATION["+fct+pso+memory"], "consensus_shift": True},
                "+fct+pso+memory+cmc": {**ABLATION["+fct+pso+memory"], "use_cmc": True}}
#: The preset the leave-one-sequence-out protocol chose for public detections (docs/tuning_report.md).
PUBLIC_PRESET = REPO / "config" / "mot17_public.yaml"
#: Seeds of the synthetic moving-camera scenes (``cnn-fct synth --scenarios moving_camera --walkers 10``).
MOVING_CAMERA_SEEDS = (1, 2, 3)
NEEDS_SHARED = {"mot17", "mot15", "cv", "images", "detectors"}


def with_overrides(config: TrackerConfig, overrides: dict) -> TrackerConfig:
    """``config`` with flat (dotted) overrides applied, e.g. ``{"embedding.momentum": 0.0}``."""
    values = config_io.flatten(config)
    values.update(overrides)
    return config_io.build(TrackerConfig, values)


def machine() -> dict:
    """OS, Python, numpy, core count and CPU model of this process."""
    return {"platform": platform.platform(), "python": platform.python_version(), "cpus": os.cpu_count(),
            "processor": platform.processor() or platform.machine(), "cpu_model": machine_info()["cpu_model"],
            "numpy": np.__version__}


def write_detections(path: Path, frames: list[tuple[int, Detections]]) -> Path:
    """Write a det.txt (7 columns) of per-frame detections, so every tracker reads the same input."""
    lines = [f"{f},-1,{b[0]:.2f},{b[1]:.2f},{b[2]:.2f},{b[3]:.2f},{s:.5f}\n"
             for f, d in frames for b, s in zip(d.boxes_tlwh, d.scores)]
    atomic_write_text(path, "".join(lines))
    return path


def unit_scores(table) -> Callable[[np.ndarray], np.ndarray]:
    """Min-max scaling of a detection table's scores to [0, 1] (MOT15 scores are unbounded)."""
    low, high = float(table.scores.min()), float(table.scores.max())
    scale = (high - low) or 1.0
    return lambda scores: (scores - low) / scale


def normalised_public_detections(sequence: MotSequence, out: Path, frames: int) -> Path:
    """Write the sequence's det.txt with scores scaled by :func:`unit_scores`, for every tracker alike."""
    table = sequence.detections()
    scaled = unit_scores(table)
    rows = []
    for frame in range(1, frames + 1):
        d = table.frame(frame)
        rows.append((frame, Detections.from_tlwh(d.boxes_tlwh, scaled(d.scores))))
    return write_detections(out, rows)


def run_ours(sequence: MotSequence, config: TrackerConfig, out_file: Path, frames: int | None) -> dict:
    total = sequence.info.length if frames is None else min(frames, sequence.info.length)
    with progress(total, sequence.name, leave=False) as bar:  # inside the bench's bar of steps
        run = track_sequence(sequence, config, max_frames=frames, on_frame=bar.update_to)
    write_results(out_file, run.rows)
    return {"tracker_ms_median": float(np.median(run.tracker_ms)), "frames": len(run.rows)}


def run_peers(bench_python: Path, sequence_dir: Path, out_dir: Path, det_path: Path, frames: int | None,
              reid: Path | None = None, errors: dict[str, str] | None = None) -> dict:
    """Run ``tools/benchmarks/run_peers.py`` in the bench venv; return peer -> median ms per frame.

    With ``reid`` the peers that look at the images (BoT-SORT, Hybrid-SORT, Deep OC-SORT, StrongSORT,
    BoostTrack) run too, with that re-ID network. A peer that failed has no timing; its error goes
    into ``errors`` when given.
    """
    command = [str(bench_python), str(REPO / "tools" / "benchmarks" / "run_peers.py"), str(sequence_dir),
               str(out_dir),
               "--detections", str(det_path)] + (["--max-frames", str(frames)] if frames else []) \
        + (["--reid-weights", str(reid)] if reid is not None else [])
    completed = subprocess.run(command, capture_output=True, text=True)
    if completed.returncode != 0:
        raise RuntimeError(f"peers failed on {sequence_dir}: {completed.stderr[-2000:]}")
    answer = json.loads(completed.stdout.strip().splitlines()[-1])
    for peer, error in answer.get("errors", {}).items():
        LOGGER.warning("peer %s failed on %s: %s", peer, sequence_dir, error)
        if errors is not None:
            errors[peer] = error
    return answer["median_ms_per_frame"]


def _truncated_gt(sequence: MotSequence, frames: int, out_root: Path) -> Path:
    """Copy a sequence's seqinfo + gt cut to the first ``frames`` frames (for partial image runs)."""
    from cnn_fct_tracker.core.data.mot import SequenceInfo, write_seqinfo

    root = out_root / sequence.name
    (root / "gt").mkdir(parents=True, exist_ok=True)
    lines = [line for line in sequence.gt_path.read_text().splitlines() if int(float(line.split(",")[0])) <= frames]
    atomic_write_text(root / "gt" / "gt.txt", "\n".join(lines) + "\n")
    info = dataclasses.replace(sequence.info, length=frames)
    write_seqinfo(root / "seqinfo.ini", SequenceInfo(**dataclasses.asdict(info)))
    return root


def compare(sequence_dirs: list[Path], results: dict[str, Path]) -> dict[str, dict]:
    """Return name -> per-sequence and combined metrics of every result folder."""
    table = {}
    for name, folder in results.items():
        files = [folder / f"{MotSequence(d).name}.txt" for d in sequence_dirs]
        table[name] = evaluate(sequence_dirs, files).metrics
    return table


def _row(name: str, metrics: dict, ms: float | None = None) -> str:
    cells = [f"{metrics[m]:.0f}" if m in ("IDSW", "FP", "FN") else f"{100 * metrics[m]:.1f}" for m in TABLE_METRICS]
    return f"| {name} | " + " | ".join(cells) + (f" | {ms:.2f} |" if ms is not None else " |")


def _table(title: str, rows: dict[str, dict], key: str, timings: dict[str, float] | None = None) -> str:
    head = "| tracker | " + " | ".join(TABLE_METRICS) + (" | ms/frame |" if timings else " |")
    lines = [f"#### {title}", "", head, "|---" * (len(TABLE_METRICS) + 1 + bool(timings)) + "|"]
    for name, metrics in rows.items():
        if key in metrics:
            lines.append(_row(name, metrics[key], timings.get(name) if timings else None))
    return "\n".join(lines) + "\n"


def detections_only(shared: Path, out: Path, config: TrackerConfig, bench_python: Path | None,
                    frames: int | None) -> tuple[str, dict]:
    """Full MOT17 sequences, public FRCNN detections, no images: the defaults, the public preset, the peers."""
    sequence_dirs = [shared / "data" / "mot17" / "train" / s for s in MOT17]
    ours_configs = {"cnn_fct (ours)": dataclasses.replace(config, **MOTION_ONLY)}
    if PUBLIC_PRESET.is_file():
        preset = config_io.build(TrackerConfig, config_io.load_yaml_parameters(PUBLIC_PRESET, "tracker_node"))
        ours_configs["cnn_fct (ours, mot17_public preset)"] = dataclasses.replace(preset, **MOTION_ONLY)
    results = {label: out / "mot17" / _folder_name(label) for label in ours_configs}
    timings: dict[str, list[float]] = {label: [] for label in ours_configs}
    eval_dirs = []
    for seq_dir in sequence_dirs:
        sequence = MotSequence(seq_dir)
        n = sequence.info.length if frames is None else min(frames, sequence.info.length)
        eval_dirs.append(seq_dir if n == sequence.info.length else _truncated_gt(sequence, n, out / "mot17" / "gt"))
        for label, ours_config in ours_configs.items():
            ours = run_ours(sequence, ours_config, results[label] / f"{sequence.name}.txt", n)
            timings[label].append(ours["tracker_ms_median"])
        if bench_python is not None:
            for peer, ms in run_peers(bench_python, seq_dir, out / "mot17" / "peers", sequence.det_path, n).items():
                results.setdefault(peer, out / "mot17" / "peers" / peer)
                timings.setdefault(peer, []).append(ms)
    metrics = compare(eval_dirs, results)
    medians = {k: float(np.median(v)) for k, v in timings.items()}
    key = COMBINED if len(eval_dirs) > 1 else MotSequence(eval_dirs[0]).name
    text = _table("MOT17 train (5 sequences), public FRCNN detections, combined", metrics, key, medians)
    for seq in [MotSequence(d).name for d in eval_dirs]:
        text += "\n" + _table(seq, metrics, seq)
    return text, {"metrics": metrics, "tracker_ms_median": medians}


def mot15_public(shared: Path, out: Path, config: TrackerConfig, bench_python: Path | None, frames: int | None,
                 reid: Path | None) -> tuple[str, dict]:
    """MOT15's public ACF detections (scores 0..140) on :data:`MOT15`: ours given them raw, the peers rescaled.

    The boxmot trackers refuse scores above 1, so every peer gets them min-max scaled into [0, 1]
    (:func:`normalised_public_detections`); ours gets the file as it is (``score_scale: auto`` finds the scale)
    and, as a check, the rescaled file too. Detections only (no images) for every tracker; then, with ``reid``,
    the full method and the peers that look at the images, all with that re-ID network.
    """
    variants = {"cnn_fct (ours, defaults, raw scores)": ({**MOTION_ONLY}, "raw"),
                "cnn_fct (ours, defaults, rescaled scores)": ({**MOTION_ONLY}, "rescaled")}
    if reid is not None:
        variants["cnn_fct (ours, full +fct+pso+memory+cnn, raw scores)"] = (
            {**FULL, "embedding.backend": "onnx", "embedding.model_path": str(reid)}, "raw")
    dirs, files, timings, errors = [], {}, {}, {}
    for name in MOT15:
        seq_dir = shared / "data" / "mot15" / "train" / name
        sequence = MotSequence(seq_dir)
        n = sequence.available_frames() if frames is None else min(frames, sequence.available_frames())
        dirs.append(seq_dir if n == sequence.info.length else _truncated_gt(sequence, n, out / "mot15" / "gt"))
        inputs = {"raw": sequence.det_path,
                  "rescaled": normalised_public_detections(sequence, out / "mot15" / name / "det_rescaled.txt", n)}
        for label, (overrides, source) in variants.items():
            result = out / "mot15" / _folder_name(label) / f"{name}.txt"
            ms = run_ours(SequenceWithDetections(seq_dir, inputs[source]), with_overrides(config, overrides), result,
                          n)["tracker_ms_median"]
            files.setdefault(label, []).append(result)
            timings.setdefault(label, []).append(ms)
        if bench_python is not None:  # with reid: the motion-only peers and those with the re-ID network
            peers_out = out / "mot15" / name / "peers"
            for peer, ms in run_peers(bench_python, seq_dir, peers_out, inputs["rescaled"], n, reid,
                                      errors).items():
                files.setdefault(f"{peer} (rescaled scores)", []).append(peers_out / peer / f"{name}.txt")
                timings.setdefault(f"{peer} (rescaled scores)", []).append(ms)
    labels = [label for label, found in files.items() if len(found) == len(dirs)]
    metrics = {label: evaluate(dirs, files[label]).metrics for label in labels}
    medians = {label: float(np.median(timings[label])) for label in labels}
    text = _table(f"MOT15 public ACF detections, {' + '.join(MOT15)} combined (peers: scores rescaled into [0, 1]; "
                  "ms/frame: median of the sequences')", metrics, COMBINED, medians)
    for seq_dir in dirs:
        text += "\n" + _table(MotSequence(seq_dir).name, metrics, MotSequence(seq_dir).name)
    return text + _failures(errors), {"metrics": metrics, "tracker_ms_median": medians, "peer_errors": errors}


def image_pipeline(shared: Path, out: Path, config: TrackerConfig, bench_python: Path | None,
                   frames: int | None, yolox: Path | None, reid: Path | None,
                   cnn_svm: Path | None = None) -> tuple[str, dict]:
    """PETS09-S2L1 and TUD-Stadtmitte with images: public and YOLOX detections, peers and ablation.

    The CNN variants use the re-ID network ``reid`` (left out without it); the detector-CNN
    variant uses the features of the ``cnn_svm`` model. With ``reid`` the peers that look at the
    images run too, with the same network. Then, per detection source, one table over both
    sequences together (TrackEval's combined scores; ms/frame the median of the two sequences').
    """
    if reid is not None:
        config = with_overrides(config, {"embedding.backend": "onnx", "embedding.model_path": str(reid)})
    text, data = "", {}
    combined: dict[str, dict] = {}  # source -> {"dirs": [...], "files": {label: [...]}, "ms": {label: [...]}}
    for name in MOT15:
        seq_dir = shared / "data" / "mot15" / "train" / name
        sequence = MotSequence(seq_dir)
        n = sequence.available_frames() if frames is None else min(frames, sequence.available_frames())
        eval_dir = seq_dir if n == sequence.info.length else _truncated_gt(sequence, n, out / name / "gt")
        sources = {"public": normalised_public_detections(sequence, out / name / "det_public.txt", n)}
        if yolox is not None:
            detector = create_detector(DetectorConfig(backend="onnx", model_path=str(yolox)))
            rows = [(f, detector.detect(image)) for f, image in sequence.frames(1, n)]
            sources["yolox_nano"] = write_detections(out / name / "det_yolox.txt", rows)
        for source, det_path in sources.items():
            results, timings = {}, {}
            view = SequenceWithDetections(seq_dir, det_path)
            variants = dict(ABLATION)
            if cnn_svm is not None:
                variants["+cnn, detector CNN features"] = {"use_cnn": True, "embedding.backend": "cnn_svm",
                                                           "embedding.model_path": str(cnn_svm)}
            for variant, overrides in variants.items():
                if variant in NEEDS_CNN and reid is None:
                    continue
                label = f"cnn_fct {variant}"
                folder = out / name / source / _folder_name(variant)
                results[label] = folder
                timings[label] = run_ours(view, with_overrides(config, overrides),
                                          folder / f"{name}.txt", n)["tracker_ms_median"]
            errors: dict[str, str] = {}
            if bench_python is not None:
                for peer, ms in run_peers(bench_python, seq_dir, out / name / source / "peers", det_path, n,
                                          reid, errors).items():
                    results[peer] = out / name / source / "peers" / peer
                    timings[peer] = ms
            metrics = compare([eval_dir], results)
            both = combined.setdefault(source, {"dirs": [], "files": {}, "ms": {}})
            both["dirs"].append(eval_dir)
            for label, folder in results.items():
                both["files"].setdefault(label, []).append(folder / f"{name}.txt")
                both["ms"].setdefault(label, []).append(timings[label])
            gt = sequence.ground_truth()
            rmse = {}
            for label, folder in results.items():
                f_, ids, boxes, _ = load_results(folder / f"{name}.txt")
                rmse[label] = centre_rmse([(boxes[f_ == k], gt.boxes_tlwh[gt.frames == k]) for k in range(1, n + 1)])[0]
            text += "\n" + _table(f"{name} ({n} frames), {source} detections", metrics, name, timings)
            text += "\nCentre RMSE (px, tracks matched to gt at IoU 0.5): " + ", ".join(
                f"{k} {v:.2f}" for k, v in rmse.items()) + "\n"
            text += _failures(errors)
            data[f"{name}/{source}"] = {"metrics": metrics, "tracker_ms_median": timings, "centre_rmse_px": rmse,
                                        "peer_errors": errors}
    for source, both in combined.items():
        if len(both["dirs"]) < 2:
            continue
        labels = [label for label, files in both["files"].items() if len(files) == len(both["dirs"])]
        metrics = {label: evaluate(both["dirs"], both["files"][label]).metrics for label in labels}
        timings = {label: float(np.median(both["ms"][label])) for label in labels}
        names = " + ".join(MotSequence(d).name for d in both["dirs"])
        text += "\n" + _table(f"{names} combined, {source} detections (ms/frame: median of the two sequences')",
                               metrics, COMBINED, timings)
        data[f"combined/{source}"] = {"sequences": [MotSequence(d).name for d in both["dirs"]],
                                      "metrics": metrics, "tracker_ms_median": timings}
    return text, data


def _failures(errors: dict[str, str]) -> str:
    """Return the report line naming the peers that failed, with their errors (empty when none did)."""
    if not errors:
        return ""
    return "\nPeers that failed (no row): " + "; ".join(f"{k}: {v}" for k, v in errors.items()) + "\n"


def _folder_name(variant: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in variant.replace("+", "plus_")).strip("_")


def train_cnn_svm(out: Path) -> tuple[Path, dict]:
    """Train the CNN+SVM detector as ``cnn-fct train-detector`` does by default (synthetic scenes)."""
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate
    from cnn_fct_tracker.core.training.detector_training import train_on_sequences

    sequences = [MotSequence(generate(SynthConfig(name=f"TRAIN-{k}", seed=100 + k, num_frames=80), out / "data"))
                 for k in range(2)]
    report = train_on_sequences(sequences, out / "cnn_svm.npz")
    return Path(report["model"]), report


def train_dense_cross_dataset(shared: Path, out: Path) -> dict[str, tuple[Path, dict]]:
    """Train the dense CNN + SVM once per MOT15 sequence, each time on every other labelled sequence.

    As ``cnn-fct train-detector --hold-out SEQ --shared SHARED`` does (defaults, 1 torch thread);
    returns held-out sequence name -> (model path, training report).
    """
    from cnn_fct_tracker.core.training.detector_training import (
        DenseTrainingConfig,
        labelled_sequences,
        train_cross_dataset,
    )

    models = {}
    for name in MOT15:
        report = train_cross_dataset(labelled_sequences(shared), name, out / f"dense_without_{name}.npz",
                                     DenseTrainingConfig(), evaluate=False)
        models[name] = (Path(report["model"]), report)
    return models


DENSE_LABEL = "cnn_svm_dense (cross-dataset: trained on the other sequences)"
PRETRAINED_LABEL = "cnn_svm_pretrained (SVM on YOLOX-nano features, cross-dataset)"


def train_pretrained_cross_dataset(shared: Path, network: Path, out: Path) -> dict[str, tuple[Path, dict]]:
    """Train the SVM on a pretrained YOLOX's features once per MOT15 sequence, on every other labelled sequence.

    As ``cnn-fct train-detector --hold-out SEQ --network NET --shared SHARED`` does (defaults, 1 thread);
    returns held-out sequence name -> (model path, training report).
    """
    from cnn_fct_tracker.core.training.detector_training import labelled_sequences
    from cnn_fct_tracker.core.training.pretrained_svm_training import PretrainedSvmTrainingConfig, train_cross_dataset

    models = {}
    for name in MOT15:
        report = train_cross_dataset(labelled_sequences(shared), name, network, out / f"pretrained_without_{name}.npz",
                                     PretrainedSvmTrainingConfig(), evaluate=False)
        models[name] = (Path(report["model"]), report)
    return models


def detector_quality(shared: Path, frames: int | None, yolox: Path | None, darknet: Path | None,
                     cnn_svm: Path | None = None, dense: dict[str, tuple[Path, dict]] | None = None,
                     pretrained: dict[str, tuple[Path, dict]] | None = None) -> tuple[str, dict]:
    """Precision, recall, F1 (score >= 0.3) and AP@0.5 of every backend, with ms per frame.

    ``dense`` and ``pretrained`` map a sequence to the dense / pretrained-feature CNN + SVM model
    trained without it: that row of the sequence is always a sequence the model never saw (and so
    is the synthetic-only ``cnn_svm``). The pretrained ones are timed with 1 and 2 threads.
    """
    backends = {"hog": DetectorConfig(backend="hog"), "regions": DetectorConfig(backend="regions")}
    if cnn_svm is not None:
        backends["cnn_svm (trained on synthetic)"] = DetectorConfig(backend="cnn_svm", model_path=str(cnn_svm))
    if yolox is not None:
        backends["onnx (yolox_nano)"] = DetectorConfig(backend="onnx", model_path=str(yolox))
    if darknet is not None:
        backends["darknet (yolo-fastest)"] = DetectorConfig(backend="darknet", model_path=str(darknet),
                                                            input_size=320)
    lines = ["| sequence | backend | precision | recall | F1 | AP@0.5 | ms/frame |", "|---|---|---|---|---|---|---|"]
    data = {}
    for name in MOT15:
        sequence = MotSequence(shared / "data" / "mot15" / "train" / name)
        gt = sequence.ground_truth()
        n = sequence.available_frames() if frames is None else min(frames, sequence.available_frames())
        table = sequence.detections()
        scaled = unit_scores(table)
        public = [(table.frame(k).boxes_tlwh, scaled(table.frame(k).scores), gt.boxes_tlwh[gt.frames == k])
                  for k in range(1, n + 1)]
        results = {"public (det.txt)": (detection_quality(public), 0.0)}
        sequence_backends = dict(backends)
        if dense and name in dense:
            model = str(dense[name][0])
            sequence_backends[DENSE_LABEL] = DetectorConfig(backend="cnn_svm_dense", model_path=model, threads=1)
            sequence_backends[DENSE_LABEL.replace("dense", "dense_fg", 1) + ", Otsu prior"] = DetectorConfig(
                backend="cnn_svm_dense_fg", model_path=model, threads=1)
        if pretrained and name in pretrained:
            model = str(pretrained[name][0])
            sequence_backends[PRETRAINED_LABEL + ", 1 thread"] = DetectorConfig(
                backend="cnn_svm_pretrained", model_path=model, threads=1)
            sequence_backends[PRETRAINED_LABEL + ", 2 threads"] = DetectorConfig(
                backend="cnn_svm_pretrained", model_path=model, threads=2)
        for label, config in sequence_backends.items():
            try:
                detector = create_detector(config)
            except ModelLoadError as error:
                LOGGER.warning("%s skipped: %s", label, error)
                continue
            segmenter = Segmenter() if config.backend in ("regions", "cnn_svm") else None
            route = FrameDetector(config, detector=detector) if config.backend.startswith("cnn_svm_dense") else None
            rows, ms = [], []
            for k, image in sequence.frames(1, n):
                start = time.perf_counter()
                if route is not None:  # the routing of track and detection_node
                    d = route(image)
                elif config.backend == "regions":
                    from cnn_fct_tracker.core.runtime.pipeline import segment_and_detect
                    d = segment_and_detect(segmenter, detector, image)
                elif segmenter is not None:  # cnn_svm: windows around the proposals, a grid where there are none
                    proposals = segmenter.process(image).boxes_tlwh
                    d = detector.detect(image, proposals if len(proposals) else None)
                else:
                    d = detector.detect(image)
                ms.append((time.perf_counter() - start) * 1e3)
                rows.append((d.boxes_tlwh, d.scores, gt.boxes_tlwh[gt.frames == k]))
            results[label] = (detection_quality(rows), float(np.median(ms)))
        for label, (q, ms) in results.items():
            lines.append(f"| {name} | {label} | {q.precision:.3f} | {q.recall:.3f} | {q.f1:.3f} | "
                         f"{q.average_precision:.3f} | {ms:.1f} |")
            data[f"{name}/{label}"] = {**dataclasses.asdict(q), "ms_per_frame_median": ms}
    return "#### Detector quality (IoU 0.5; P/R/F1 at score >= 0.3)\n\n" + "\n".join(lines) + "\n", data


def speed(config: TrackerConfig, reid: Path | None = None, repeats: int = 200) -> tuple[str, dict]:
    """Median ms per frame: association + Kalman with 50 objects; the full tracker with 20 at 640x480."""
    import tempfile

    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    rng = np.random.default_rng(0)
    starts = rng.uniform(0, 1800, size=(50, 2))
    tracker = Tracker(dataclasses.replace(config, **MOTION_ONLY))
    ms = []
    for t in range(repeats):
        boxes = np.concatenate([starts + t * 2.0, np.full((50, 2), [40.0, 100.0])], axis=1)
        detections = Detections.from_tlwh(boxes + rng.normal(0, 1, boxes.shape), np.full(50, 0.9))
        start = time.perf_counter()
        tracker.update(detections)
        ms.append((time.perf_counter() - start) * 1e3)
    skeleton = float(np.median(ms[10:]))
    with tempfile.TemporaryDirectory() as work:
        root = generate(SynthConfig(name="SPEED", num_frames=150, num_walkers=26, scenarios=()), work)
        sequence = MotSequence(root)
        full = {}
        variants = ["+fct", "+fct+pso+memory"]
        if reid is not None:
            config = with_overrides(config, {"embedding.backend": "onnx", "embedding.model_path": str(reid)})
            variants += ["full (+fct+pso+memory+cnn)", "full, CNN on every detection"]
        for variant in variants:
            run = track_sequence(sequence, with_overrides(config, ABLATION[variant]))
            counts = np.array([len(o) for _, o in run.rows])
            busy = counts >= 15  # the frames with 15+ people on screen
            full[variant] = float(np.median(run.tracker_ms[busy])) if busy.any() else float("nan")
            objects = int(np.median(counts[busy])) if busy.any() else 0
    text = ("#### Speed (median ms per frame, tracker only; detector time is in the detector table)\n\n"
            f"- association + Kalman, 50 objects: {skeleton:.3f} ms\n"
            + "".join(f"- full tracker {k}, 640x480, frames with 15+ people (median {objects}): {v:.2f} ms\n"
                      for k, v in full.items()))
    return text, {"association_kalman_50_objects_ms": skeleton, "full_tracker_ms": full, "objects_median": objects}


def camera_motion_ms(sequence_dirs: list[Path], config: CameraMotionConfig) -> dict:
    """Time the camera-motion estimate alone on every frame of ``sequence_dirs`` (median and 95th percentile, ms).

    Wall-clock and process CPU time: on a shared machine the first includes waiting for a core.
    """
    ms: list[float] = []
    cpu_ms: list[float] = []
    counts: dict[str, int] = {}
    for seq_dir in sequence_dirs:
        sequence = MotSequence(seq_dir)
        table, estimator = sequence.detections(), CameraMotionEstimator(config)
        for index, image in sequence.frames(1, sequence.info.length):
            boxes = table.frame(index).boxes_tlwh
            start, cpu_start = time.perf_counter(), time.process_time()
            estimator.estimate(image, boxes)
            ms.append((time.perf_counter() - start) * 1e3)
            cpu_ms.append((time.process_time() - cpu_start) * 1e3)
        for reason, count in estimator.counts.items():
            counts[reason] = counts.get(reason, 0) + count
    return {"median_ms": float(np.median(ms)), "p95_ms": float(np.percentile(ms, 95)),
            "cpu_median_ms": float(np.median(cpu_ms)), "cpu_p95_ms": float(np.percentile(cpu_ms, 95)),
            "frames": len(ms), "counts": counts}


def moving_camera(out: Path, config: TrackerConfig, frames: int | None) -> tuple[str, dict]:
    """Synthetic moving-camera scenes (a walking robot's camera: fast pans, zoom, bounce), with and without cmc.

    Three 640x480 scenes of ``frames`` frames (200 by default), ten walkers each; every variant of
    :data:`CMC_ABLATION` on the scenes' detections and images, then the estimate's own time.
    """
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    n = frames or 200
    data_dir = out / "moving_camera" / "data"
    sequence_dirs = [generate(SynthConfig(name=f"MOVING-{seed}", seed=seed, num_frames=n, num_walkers=10,
                                          scenarios=("moving_camera",)), data_dir) for seed in MOVING_CAMERA_SEEDS]
    base = dataclasses.replace(config, **MOTION_ONLY, use_cmc=False)
    results, timings = {}, {}
    for variant, overrides in CMC_ABLATION.items():
        label = f"cnn_fct {variant}"
        folder = out / "moving_camera" / _folder_name(variant)
        ms = [run_ours(MotSequence(d), with_overrides(base, overrides), folder / f"{MotSequence(d).name}.txt",
                       None)["tracker_ms_median"] for d in sequence_dirs]
        results[label], timings[label] = folder, float(np.median(ms))
    metrics = compare(sequence_dirs, results)
    estimate = camera_motion_ms(sequence_dirs, config.cmc)
    names = [MotSequence(d).name for d in sequence_dirs]
    text = _table(f"Moving camera, synthetic ({len(names)} scenes x {n} frames, 10 walkers), combined",
                  metrics, COMBINED, timings)
    text += "\nID switches per scene: " + "; ".join(
        f"{label}: " + ", ".join(f"{metrics[label][k]['IDSW']:.0f}" for k in names) for label in results) + "\n"
    text += (f"\nCamera-motion estimate alone (640x480, downscale {config.cmc.downscale:g}): median "
             f"{estimate['median_ms']:.2f} ms, 95th percentile {estimate['p95_ms']:.2f} ms per frame (CPU "
             f"{estimate['cpu_median_ms']:.2f} / {estimate['cpu_p95_ms']:.2f} ms) over "
             f"{estimate['frames']} frames; identity on {estimate['frames'] - estimate['counts']['estimated']} "
             f"({', '.join(f'{k} {v}' for k, v in estimate['counts'].items() if v and k != 'estimated')}).\n")
    return text, {"metrics": metrics, "tracker_ms_median": timings, "estimate": estimate, "scenes": names}


def _pyplot():
    """Return ``matplotlib.pyplot`` on the Agg backend (files only, no display needed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


#: What the headline plots show, per tracker: two scores in percent and the ID switches.
PLOT_METRICS = ("HOTA", "IDF1", "IDSW")
#: Our rows in the image-pipeline plot (the tables have every ablation row; the plot compares with the peers).
IMAGE_PLOT_VARIANTS = ("cnn_fct skeleton", "cnn_fct +fct+pso+memory", "cnn_fct full (+fct+pso+memory+cnn)")
#: The report sections the headline plots read (``report.json`` keys).
PLOTTED_SECTIONS = ("detections_only", "image_pipeline", "moving_camera")
OURS_COLOUR, PEER_COLOUR = "tab:blue", "tab:gray"
PLOTS_BEGIN = "<!-- headline plots: written by cnn-fct bench (or bench --plots-from REPORT.json) -->"
PLOTS_END = "<!-- end of headline plots -->"


def headline_splits(sections: dict[str, dict]) -> dict[str, tuple[str, dict[str, dict[str, dict]]]]:
    """Return the headline comparisons of a bench's results, one per split.

    Parameters
    ----------
    sections : dict
        ``report.json``'s section data: ``detections_only`` (``metrics``: tracker -> sequence -> metrics),
        ``image_pipeline`` (``combined/<source>`` -> ``metrics``) and ``moving_camera`` (``metrics``); any may
        be missing.

    Returns
    -------
    dict
        File stem -> (title, source -> tracker -> combined metrics). MOT17 public and the moving camera have
        one source, the image sequences one per detection source (public, yolox_nano).
    """
    splits: dict[str, tuple[str, dict[str, dict[str, dict]]]] = {}
    mot17 = sections.get("detections_only")
    if mot17:
        splits["plot_mot17_public"] = ("MOT17 train, public FRCNN detections (5 sequences combined)",
                                       {"public FRCNN": _combined(mot17["metrics"])})
    images = sections.get("image_pipeline")
    if images:
        sources = {key.split("/", 1)[1]: _combined(value["metrics"], keep=_image_plot_row)
                   for key, value in images.items() if key.startswith("combined/")}
        if sources:
            splits["plot_images_combined"] = ("PETS09-S2L1 + TUD-Stadtmitte combined, with images", sources)
    moving = sections.get("moving_camera")
    if moving:
        scenes = len(moving.get("scenes", ())) or "the"
        splits["plot_moving_camera"] = (f"Moving camera, synthetic ({scenes} scenes combined; ours only, with "
                                        "and without motion compensation)", {"synthetic": _combined(moving["metrics"])})
    return splits


def _image_plot_row(label: str) -> bool:
    return not label.startswith("cnn_fct") or label in IMAGE_PLOT_VARIANTS


def _combined(metrics: dict[str, dict], keep: Callable[[str], bool] = lambda label: True) -> dict[str, dict]:
    """Return tracker -> its combined metrics (the only sequence's when there is one)."""
    rows = {}
    for label, per_sequence in metrics.items():
        if keep(label):
            rows[label] = per_sequence[COMBINED] if COMBINED in per_sequence else next(iter(per_sequence.values()))
    return rows


def plot_split(title: str, sources: dict[str, dict[str, dict]], path: Path) -> Path:
    """Write one split's grouped bars as a PNG: one panel per metric of :data:`PLOT_METRICS`.

    In each panel every tracker is a group of bars, one per detection source; ours (``cnn_fct``) are
    named in bold. HOTA and IDF1 are in percent, IDSW a count (lower is better).
    """
    labels = list(dict.fromkeys(label for rows in sources.values() for label in rows))
    if not labels:
        raise ValueError(f"plot {path.name}: no trackers to plot")
    plt = _pyplot()
    height = 0.8 / len(sources)
    figure, axes = plt.subplots(1, len(PLOT_METRICS), figsize=(13, 1.6 + 0.42 * len(labels) * max(1, len(sources) / 2)),
                                dpi=110, sharey=True)
    positions = np.arange(len(labels))
    for axis, metric in zip(axes, PLOT_METRICS):
        scale = 1.0 if metric == "IDSW" else 100.0
        for k, (source, rows) in enumerate(sources.items()):
            values = np.array([scale * rows[label][metric] if label in rows else np.nan for label in labels])
            offsets = positions - 0.4 + height * (k + 0.5)
            # One source: ours in colour, the peers grey; several: a colour per source (ours named in bold).
            colour = [OURS_COLOUR if label.startswith("cnn_fct") else PEER_COLOUR for label in labels] \
                if len(sources) == 1 else None
            bars = axis.barh(offsets, np.nan_to_num(values), height=height * 0.92, label=source, color=colour)
            for bar, value in zip(bars, values):
                if np.isfinite(value):
                    axis.annotate(f"{value:.0f}" if metric == "IDSW" else f"{value:.1f}",
                                  (bar.get_width(), bar.get_y() + bar.get_height() / 2), xytext=(2, 0),
                                  textcoords="offset points", va="center", fontsize=7)
        axis.set_title(f"{metric} (lower is better)" if metric == "IDSW" else f"{metric} (%)")
        axis.margins(x=0.15)
        axis.grid(axis="x", alpha=0.3)
    axes[0].set_yticks(positions, labels)
    axes[0].invert_yaxis()  # the tables' order, top to bottom
    for tick, label in zip(axes[0].get_yticklabels(), labels):
        if label.startswith("cnn_fct"):
            tick.set_fontweight("bold")
    figure.suptitle(title)
    figure.tight_layout()
    if len(sources) > 1:  # above the panels, where it hides no bar
        figure.subplots_adjust(top=1 - 0.9 / figure.get_figheight())
        figure.legend(*axes[0].get_legend_handles_labels(), title="detections", loc="upper right", ncols=len(sources),
                      fontsize=8, title_fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
    return path


def write_headline_plots(sections: dict[str, dict], out: Path, source_note: str = "") -> tuple[str, list[Path]]:
    """Write the PNGs of :func:`headline_splits` into ``out``; return the markdown section linking them.

    Parameters
    ----------
    sections : dict
        Section data as in ``report.json`` (see :func:`headline_splits`).
    out : Path
        The report's folder: the PNGs go beside it, so the links are bare file names.
    source_note : str
        Where the numbers come from, said under the heading (e.g. the JSON block they were read from).

    Returns
    -------
    (markdown between :data:`PLOTS_BEGIN` and :data:`PLOTS_END`, the PNG paths); no PNG, empty text.
    """
    splits = headline_splits(sections)
    if not splits:
        return "", []
    paths, lines = [], [PLOTS_BEGIN, "## Headline comparisons (plots)", "",
                        "HOTA, IDF1 (percent) and ID switches of ours (bold) against each peer, TrackEval's combined "
                        "scores of each split; the numbers are those of the tables below." + (
                            f" {source_note}" if source_note else ""), ""]
    for stem, (title, sources) in splits.items():
        path = plot_split(title, sources, out / f"{stem}.png")
        paths.append(path)
        lines += [f"![{title}]({path.name})", ""]
    lines.append(PLOTS_END)
    return "\n".join(lines) + "\n", paths


def latest_sections(report: dict) -> tuple[dict[str, dict], dict[str, str]]:
    """Return the plotted sections of a saved ``report.json`` and where each was found.

    A block whose key starts with ``rerun_`` (a later run of some sections, merged into the report by hand)
    replaces the top-level section of the same name; the last such block wins.
    """
    sections = {k: report[k] for k in PLOTTED_SECTIONS if isinstance(report.get(k), dict)}
    origin = {k: "top level" for k in sections}
    for key, block in report.items():
        if key.startswith("rerun_") and isinstance(block, dict):
            for name in PLOTTED_SECTIONS:
                if isinstance(block.get(name), dict):
                    sections[name], origin[name] = block[name], key
    return sections, origin


def replace_plots_section(markdown: str, section: str) -> str:
    """Return ``markdown`` with its headline-plots section replaced by ``section``.

    Without one, ``section`` goes before the first ``####`` heading (after the report's header), or at the end.
    """
    if PLOTS_BEGIN in markdown and PLOTS_END in markdown:
        start, end = markdown.index(PLOTS_BEGIN), markdown.index(PLOTS_END) + len(PLOTS_END)
        return markdown[:start] + section.rstrip("\n") + markdown[end:]
    lines = markdown.splitlines(keepends=True)
    at = next((i for i, line in enumerate(lines) if line.startswith("#### ")), len(lines))
    return "".join(lines[:at]) + section + "\n" + "".join(lines[at:])


def plots_from_report(json_path: Path, markdown_path: Path | None = None) -> list[Path]:
    """``cnn-fct-lab bench --plots-from REPORT.json``: the headline plots of a saved bench, without re-running it.

    The PNGs are written beside ``json_path`` and linked from ``markdown_path`` (default: the ``.md`` of the
    same name beside it), whose headline-plots section is replaced (or added, see :func:`replace_plots_section`).

    Raises
    ------
    ValueError
        Naming the file, when it is not a bench report, has none of the plotted sections or lacks the metrics.
    """
    json_path = Path(json_path)
    markdown_path = json_path.with_suffix(".md") if markdown_path is None else Path(markdown_path)
    try:
        report = json.loads(json_path.read_text())
    except json.JSONDecodeError as error:
        raise ValueError(f"--plots-from {json_path}: not JSON ({error})") from None
    if not markdown_path.is_file():
        raise ValueError(f"--plots-from {json_path}: no report {markdown_path} beside it to link the plots from")
    sections, origin = latest_sections(report) if isinstance(report, dict) else ({}, {})
    if not sections:
        raise ValueError(f"--plots-from {json_path}: none of the sections {', '.join(PLOTTED_SECTIONS)} found")
    note = (f"Drawn by `cnn-fct-lab bench --plots-from {json_path}` from {json_path.name}: "
            + "; ".join(f"{name} ({where})" for name, where in origin.items()) + ".")
    try:
        text, paths = write_headline_plots(sections, json_path.parent, note)
    except (KeyError, TypeError, AttributeError, StopIteration) as error:
        raise ValueError(f"--plots-from {json_path}: a section lacks its metrics ({error!r})") from None
    except ValueError as error:  # e.g. a split with no tracker in it
        raise ValueError(f"--plots-from {json_path}: {error}") from None
    atomic_write_text(markdown_path, replace_plots_section(markdown_path.read_text(), text))
    return paths


def pso_fitness_plot(out: Path) -> tuple[str, dict]:
    """Plot the paper's "fitness over iterations": mean and spread of the swarms' best fitness per iteration."""
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate

    root = generate(SynthConfig(name="PSO", num_frames=150), out / "pso_data")
    run = track_sequence(MotSequence(root), TrackerConfig(use_fct=True, fct=FctConfig(search="pso")))
    if not run.pso_fitness:
        return "#### PSO fitness over iterations\n\nNo swarm ran.\n", {}
    # Fitness is relative to the swarm's start, so swarms on different targets can be averaged.
    curves = np.array([f - f[0] for f in run.pso_fitness])
    mean, q25, q75 = curves.mean(axis=0), np.percentile(curves, 25, axis=0), np.percentile(curves, 75, axis=0)
    plt = _pyplot()
    figure, axis = plt.subplots(figsize=(5, 3.2), dpi=120)
    iterations = np.arange(len(mean))
    axis.plot(iterations, mean, marker="o", label=f"mean of {len(curves)} swarms")
    axis.fill_between(iterations, q25, q75, alpha=0.3, label="25-75 %")
    axis.set_xlabel("iteration")
    axis.set_ylabel("best fitness gain")
    axis.set_title("PSO refinement (synthetic scene)")
    axis.legend()
    figure.tight_layout()
    figure.savefig(out / "pso_fitness.png")
    plt.close(figure)
    text = ("#### PSO fitness over iterations\n\n![PSO fitness](pso_fitness.png)\n\n"
            f"{len(curves)} swarms; mean best-fitness gain per iteration: "
            + ", ".join(f"{v:.1f}" for v in mean) + "\n")
    return text, {"swarms": len(curves), "mean_gain_per_iteration": mean.tolist()}


def cross_validation(shared: Path, out: Path, config: TrackerConfig, command: str) -> tuple[str, dict]:
    """Leave-one-sequence-out tuning over the five MOT17 sequences (what ``cnn-fct-lab tune`` does)."""
    from .tuning import tune

    sequence_dirs = [shared / "data" / "mot17" / "train" / s for s in MOT17]
    report = tune(sequence_dirs, out / "cv", config, command=command)
    text = report.to_markdown().replace("# Leave-one-sequence-out tuning", "## MOT17, leave-one-sequence-out", 1)
    text += ("\nThe peers run with their documented defaults (nothing is tuned for them), so their in-sample numbers "
             "in the MOT17 table are also their cross-validated ones.\n")
    return text, {"folds": report.folds, "cross_validated": report.cross_validated, "in_sample": report.in_sample,
                  "shipped": report.shipped}


def run_benchmark(shared: Path, out: Path, bench_python: Path | None, config: TrackerConfig,
                  frames: int | None = None, image_frames: int | None = None, command: str = "",
                  sections: tuple[str, ...] = SECTIONS, budget: int = DEFAULT_BUDGET,
                  seed: int = DEFAULT_SEED, skipped: dict[str, str] | None = None) -> Path:
    """Run the chosen parts (default: all of :data:`SECTIONS`) and write ``out/report.md`` and ``out/report.json``.

    ``budget`` and ``seed`` are the ``per_detector`` section's tuning protocol (see :mod:`cnn_fct_lab.per_detector`);
    ``skipped`` names the sections not run and why (in the report).
    """
    skipped = dict(skipped or {})
    unknown = set(sections) - set(SECTIONS)
    if unknown:
        raise ValueError(f"unknown bench section(s) {sorted(unknown)}; choose from {', '.join(SECTIONS)}")
    out.mkdir(parents=True, exist_ok=True)
    models = shared / "models"
    started = time.time()
    parts: dict[str, tuple[str, dict]] = {}
    training_needed = bool({"images", "detectors"} & set(sections))
    # One step per section (and the detector training some need); each sequence tracked draws its own bar.
    with progress(len(sections) + training_needed, "bench", unit="step") as bar:
        cnn_svm, training = (None, {})
        if training_needed:
            bar.set_postfix(section="train cnn_svm")
            cnn_svm, training = train_cnn_svm(out / "cnn_svm")
            bar.update()
        for section in (s for s in RUN_ORDER if s in sections):
            bar.set_postfix(section=section)
            _run_section(section, parts, shared, out, bench_python, config, frames, image_frames, command, models,
                         cnn_svm, training, (budget, seed))
            bar.update()
    header = (f"# cnn_fct_tracker benchmark\n\nCommand: `{command}`\n\nMachine: {json.dumps(machine())}\n\n"
              f"Tracker parameters: {json.dumps(config_io.flatten(config))}\n\n"
              f"Sections: {', '.join(s for s in SECTIONS if s in sections)}. "
              + "".join(f"Skipped: {', '.join(k for k in skipped if skipped[k] == why)} ({why}). "
                        for why in dict.fromkeys(skipped.values())) +
              f"Peers: {'run with their documented defaults' if bench_python else 'not run (no bench environment)'}"
              f"; wall time {time.time() - started:.0f} s.\n\n")
    plots, _ = write_headline_plots({k: v[1] for k, v in parts.items()}, out)
    atomic_write_text(out / "report.md", header + plots + "\n".join(p[0] for p in parts.values()))
    atomic_write_text(out / "report.json", json.dumps({
        "command": command, "machine": machine(), "tracker_parameters": config_io.flatten(config),
        "sections": [s for s in SECTIONS if s in sections], "skipped_sections": skipped,
        **{k: v[1] for k, v in parts.items()}},
        indent=2, default=float))
    return out / "report.md"


def _run_section(section: str, parts: dict[str, tuple[str, dict]], shared: Path, out: Path,
                 bench_python: Path | None, config: TrackerConfig, frames: int | None, image_frames: int | None,
                 command: str, models: Path, cnn_svm: Path | None, training: dict,
                 tuning_protocol: tuple[int, int] = (DEFAULT_BUDGET, DEFAULT_SEED)) -> None:
    """Run one section of :func:`run_benchmark`, adding its (markdown, data) to ``parts``.

    ``tuning_protocol`` is the ``per_detector`` section's (budget, seed).
    """
    yolox = models / "yolox_nano.onnx" if (models / "yolox_nano.onnx").is_file() else None
    darknet = models / "yolo-fastest-1.1_body.cfg" if (models / "yolo-fastest-1.1_body.cfg").is_file() else None
    reid = models / "osnet_x0_25_msmt17.onnx" if (models / "osnet_x0_25_msmt17.onnx").is_file() else None
    if section == "mot17":
        parts["detections_only"] = detections_only(shared, out, config, bench_python, frames)
    elif section == "mot15":
        parts["mot15_public"] = mot15_public(shared, out, config, bench_python, image_frames, reid)
    elif section == "cv":
        parts["cross_validation"] = cross_validation(shared, out, config, command)
    elif section == "per_detector":
        parts["per_detector"] = per_detector(shared, out, config, *tuning_protocol)
    elif section == "images":
        parts["image_pipeline"] = image_pipeline(shared, out, config, bench_python, image_frames, yolox, reid,
                                                 cnn_svm)
    elif section == "detectors":
        started_dense = time.time()
        dense = train_dense_cross_dataset(shared, out / "cnn_svm_dense")
        dense_seconds = (time.time() - started_dense) / max(1, len(dense))
        started_pretrained = time.time()
        pretrained = train_pretrained_cross_dataset(shared, yolox, out / "cnn_svm_pretrained") if yolox else {}
        pretrained_seconds = (time.time() - started_pretrained) / max(1, len(pretrained))
        text, data = detector_quality(shared, image_frames, yolox, darknet, cnn_svm, dense, pretrained)
        parts["detectors"] = (
            text + "\nThe cnn_svm model: `cnn-fct train-detector` defaults (two synthetic scenes, 80 frames "
            f"each); on its held-out synthetic frames precision {training.get('precision')}, recall "
            f"{training.get('recall')}, AP@0.5 {training.get('average_precision')}. The cnn_svm_dense rows: "
            "`cnn-fct train-detector --hold-out SEQ` defaults, one model per sequence trained on every other "
            "labelled sequence (" + "; ".join(f"without {k}: {', '.join(v[1]['trained_on'])}"
                                             for k, v in dense.items())
            + f"), about {dense_seconds:.0f} s of training each; every AP is on a sequence its model never saw. "
            "The cnn_svm_pretrained rows: `cnn-fct train-detector --hold-out SEQ --network "
            f"{yolox.name if yolox else 'yolox_nano.onnx'}` defaults, the same protocol, about "
            f"{pretrained_seconds:.0f} s each.\n",
            {**data, "cnn_svm_training": training,
             "cnn_svm_dense_training": {k: v[1] for k, v in dense.items()},
             "cnn_svm_pretrained_training": {k: v[1] for k, v in pretrained.items()}})
    elif section == "speed":
        parts["speed"] = speed(config, reid)
    elif section == "pso":
        parts["pso"] = pso_fitness_plot(out)
    elif section == "cmc":
        parts["moving_camera"] = moving_camera(out, config, image_frames)
    elif section == "scale":
        parts["scale"] = run_scale(out, dataclasses.replace(config, **MOTION_ONLY, use_cmc=False), bench_python,
                                   command=command)


def parse_sections(value: str | None) -> tuple[str, ...]:
    """Split ``"scale,speed"`` into ``("scale", "speed")``; None or empty gives every section."""
    if not value:
        return SECTIONS
    chosen = tuple(s.strip() for s in value.split(",") if s.strip())
    unknown = [s for s in chosen if s not in SECTIONS]
    if unknown:
        raise ValueError(f"--only: unknown section(s) {unknown}; choose from {', '.join(SECTIONS)}")
    return chosen


def bench(shared: Path, out_dir: Path, *, bench_python: Path | None = None, params_file: Path | None = None,
          frames: int | None = None, image_frames: int | None = None, only: str | None = None,
          command: str = "cnn-fct-lab bench", budget: int = DEFAULT_BUDGET, seed: int = DEFAULT_SEED) -> Path:
    """Run the benchmark (``cnn-fct-lab bench``); return the path of its ``report.md``.

    Parameters
    ----------
    shared : the shared data folder (``data/mot17``, ...; needed by the sections of :data:`NEEDS_SHARED`)
    out_dir : where the report and the runs go
    bench_python : python of the environment with the peers installed (None: no peer rows)
    params_file : ROS 2 params file whose ``tracker_node`` section is our tracker's configuration (None: defaults)
    frames, image_frames : only the first frames of the MOT17 and of the image sequences (None: all)
    only : comma list of :data:`SECTIONS` (None: all of them)
    command : the command line, recorded in the report
    budget, seed : the ``per_detector`` section's grid points tried besides the defaults (0: the whole grid) and
        the seed of their sample

    Raises
    ------
    ValueError
        An unknown section, missing shared data or bench python, a bad params file, a negative budget, an
        ``out_dir`` that is not empty and was not written by the bench (:func:`claim_output_dir`); before any work.
    """
    shared = Path(shared)
    sections = parse_sections(only)
    skipped = {}
    if set(sections) & NEEDS_SHARED and not (shared / "data").is_dir():
        if only is not None:  # asked for by name: refused
            raise ValueError(f"shared data not found at {shared} (pass --shared or set CNN_FCT_SHARED)")
        # all of them: the rest still run, and the report says which were skipped and why
        skipped = {s: f"shared data not found at {shared} (pass --shared or set CNN_FCT_SHARED)"
                   for s in sections if s in NEEDS_SHARED}
        sections = tuple(s for s in sections if s not in NEEDS_SHARED)
        LOGGER.warning("bench: %s skipped: %s", ", ".join(skipped), next(iter(skipped.values())))
    bench_python = Path(bench_python) if bench_python else None
    if bench_python is not None and not bench_python.is_file():
        raise ValueError(f"bench python {bench_python} not found (make bench creates .venv-bench)")
    if budget < 0:
        raise ValueError(f"--budget: must be >= 0 (0: the whole grid), got {budget}")
    config = config_io.tracker_config_from(params_file)
    # a folder of someone else's is refused, nothing in it touched
    out_dir = claim_output_dir(Path(out_dir), "bench", program="cnn-fct-lab")
    return run_benchmark(shared, out_dir, bench_python, config, frames, image_frames, command=command,
                         sections=sections, budget=budget, seed=seed, skipped=skipped)

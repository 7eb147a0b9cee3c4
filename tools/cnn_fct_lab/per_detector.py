# SPDX-License-Identifier: Apache-2.0
"""The bench's ``per_detector`` section: the dataclass defaults against the cross-validated best, per detector.

For every detector the package can run or replay (issue 23 §2: MOT17 public FRCNN, MOT15 public ACF with its raw
scores, and YOLOX-nano, Yolo-Fastest and the store's ``cnn_svm_pretrained`` on the two MOT15 image sequences) the
leave-one-sequence-out protocol of :mod:`cnn_fct_lab.tuning` runs on that detector's detections: the defaults
scored in-sample, the folds' choices scored on the sequences they did not see. An image detector runs once per
frame, as ``cnn-fct-lab tune --detector BACKEND --model NAME`` does (:func:`~cnn_fct_lab.tuning.detect_once`);
its detections are kept in the bench's folder and a later run with the same detector, model and sequences reads
them instead of detecting again. A detector whose model is not in the store is a row that says so.
"""

from __future__ import annotations

import dataclasses
import json
import time
from dataclasses import dataclass
from pathlib import Path

from cnn_fct_tracker.core import model_store
from cnn_fct_tracker.core.data.mot import MotSequence, atomic_write_text
from cnn_fct_tracker.core.detection.detectors import DetectorConfig
from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

from .tuning import TuningReport, _describe, detect_once, tune

#: The MOT17 and MOT15 sequences of ``../shared`` the rows use (the bench's ``MOT17`` and ``MOT15``).
MOT17_SEQUENCES = ("MOT17-02-FRCNN", "MOT17-04-FRCNN", "MOT17-05-FRCNN", "MOT17-09-FRCNN", "MOT17-11-FRCNN")
MOT15_SEQUENCES = ("TUD-Stadtmitte", "PETS09-S2L1")
#: The documented protocol (docs/tuning_report.md): the defaults and 60 seeded grid samples.
DEFAULT_BUDGET = 60
DEFAULT_SEED = 0
#: Inference threads of the image detectors (one per frame, as the hand-made table was measured).
DETECTOR_THREADS = 1
#: Reported per row: defaults and cross-validated best, the best − defaults column is in HOTA points.
COLUMNS = ("HOTA", "IDF1", "IDSW")


@dataclass(frozen=True)
class DetectorRow:
    """One row of the table: a detector and the sequences it is scored on.

    Attributes
    ----------
    label : what the table calls it, with its score scale
    sequences : MOTChallenge folders with ground truth (at least two: one fold per sequence)
    backend : ``public`` (each sequence's own det/det.txt) or a :class:`DetectorConfig` backend run on the images
    model : the backend's store name or model path (None for ``public``)
    """

    label: str
    sequences: tuple[Path, ...]
    backend: str = "public"
    model: str | None = None

    @property
    def folder(self) -> str:
        """The row's folder name in the section's output (letters, digits and underscores)."""
        return "".join(c if c.isalnum() else "_" for c in self.label.split(" (")[0]).strip("_").lower()


def shared_rows(shared: Path) -> list[DetectorRow]:
    """Return the rows of issue 23 §2 on the sequences of ``shared`` (its ``data/mot17`` and ``data/mot15``)."""
    mot17 = tuple(shared / "data" / "mot17" / "train" / name for name in MOT17_SEQUENCES)
    mot15 = tuple(shared / "data" / "mot15" / "train" / name for name in MOT15_SEQUENCES)
    return [DetectorRow("MOT17 public FRCNN ([0, 1])", mot17),
            DetectorRow("MOT15 public ACF (0..140, raw)", mot15),
            DetectorRow("YOLOX-nano (COCO, onnx)", mot15, "onnx", "yolox_nano"),
            DetectorRow("Yolo-Fastest 1.1 (darknet)", mot15, "darknet", "yolo_fastest"),
            DetectorRow("store cnn_svm_pretrained (the package's CNN + SVM)", mot15, "cnn_svm_pretrained",
                        "cnn_svm_pretrained")]


def missing_model(model: str) -> str | None:
    """Return why ``model`` (a store name or a path) cannot be loaded from the store, or None when it can."""
    if model_store.is_model_name(model) and not Path(model).exists():
        if model in model_store.TRAINED_MODELS:
            path = model_store.trained_path(model)
            if not path.is_file():
                return (f"{model} not in the store ("
                        + model_store.TRAINED_MODELS[model].command.format(out=path) + ")")
            return None
        if model in model_store.KNOWN_MODELS:
            installed = model_store.installed_path(model) is not None
            return None if installed else f"{model} not in the store ({model_store.install_hint()})"
    return None if Path(model).exists() else f"{model} not found (neither a file nor a model in the store)"


def _source_key(row: DetectorRow, config: DetectorConfig) -> dict:
    """Return what the cached detections of ``row`` were computed from: a change means detecting again."""
    model = model_store.resolve_model(str(row.model))
    files = [model] + ([model.with_suffix(".weights")] if model.suffix == ".cfg" else [])
    return {"detector": dataclasses.asdict(config),
            "model_files": {str(p.resolve()): [p.stat().st_size, p.stat().st_mtime_ns] for p in files if p.is_file()},
            "sequences": {str(Path(d).resolve()): MotSequence(d).info.length for d in row.sequences}}


def cached_detections(row: DetectorRow, folder: Path) -> tuple[dict[str, Path], bool]:
    """Return the row's det.txt per sequence name and whether they came from the cache in ``folder``.

    The detections are computed once (:func:`~cnn_fct_lab.tuning.detect_once`) into ``folder/detections`` with
    ``folder/source.json`` written last; a later call with the same detector, model file and sequences reads them.
    """
    config = DetectorConfig(backend=row.backend, model_path=str(row.model), threads=DETECTOR_THREADS)
    key = _source_key(row, config)
    names = [MotSequence(d).name for d in row.sequences]
    files = {name: folder / "detections" / f"{name}.txt" for name in names}
    source = folder / "source.json"
    try:
        cached = json.loads(source.read_text()) == key
    except (OSError, ValueError):
        cached = False
    if cached and all(path.is_file() for path in files.values()):
        return files, True
    if source.is_file():
        source.unlink()  # the detections about to be replaced are no longer those of the old key
    files = detect_once(list(row.sequences), config, folder)
    atomic_write_text(source, json.dumps(key, indent=2, sort_keys=True) + "\n")
    return files, False


def _points(metrics: dict[str, float]) -> dict[str, float]:
    """HOTA and IDF1 in percent rounded as the table shows them (0.1), IDSW a count."""
    return {"HOTA": round(100 * metrics["HOTA"], 1), "IDF1": round(100 * metrics["IDF1"], 1),
            "IDSW": int(round(metrics["IDSW"]))}


def score_row(row: DetectorRow, out: Path, config: TrackerConfig, budget: int, seed: int) -> dict:
    """Run the protocol for one row; return its entry of the section's data (``skipped`` says why it did not run)."""
    entry: dict = {"label": row.label, "sequences": [Path(d).name for d in row.sequences], "backend": row.backend,
                   "model": row.model}
    absent = [str(d) for d in row.sequences if not (Path(d) / "seqinfo.ini").is_file()]
    if absent:
        return {**entry, "skipped": f"sequence(s) not found: {', '.join(absent)}"}
    if row.backend != "public":
        reason = missing_model(str(row.model))
        if reason:
            return {**entry, "skipped": reason}
    started = time.perf_counter()
    detections, from_cache = (None, False) if row.backend == "public" else cached_detections(row, out / row.folder)
    report: TuningReport = tune(list(row.sequences), out / row.folder, config, budget=budget, seed=seed,
                                command=f"per_detector {row.label}", detections=detections)
    defaults, best = _points(report.in_sample["defaults"]["metrics"]), _points(report.cross_validated)
    return {**entry, "defaults": defaults, "cross_validated": best,
            "best_minus_defaults_hota": round(best["HOTA"] - defaults["HOTA"], 1),
            "folds": [{"held_out": f["held_out"], "chosen": f["chosen"]} for f in report.folds],
            "shipped": report.shipped, "candidates": len(report.candidates),
            "detections_cached": from_cache, "seconds": round(time.perf_counter() - started, 1)}


def _cells(metrics: dict) -> str:
    return f"{metrics['HOTA']:.1f} / {metrics['IDF1']:.1f} / {metrics['IDSW']}"


def table(rows: list[dict], budget: int, seed: int) -> str:
    """Return the section's markdown: one line per row, a skipped row saying why."""
    lines = ["#### One default set across detectors (issue 23 §2): defaults vs the cross-validated best", "",
             f"Leave-one-sequence-out among the defaults and {budget} seeded samples of `tuning.DEFAULT_GRID` "
             f"(seed {seed}), detections only; HOTA / IDF1 in percent. The defaults column is in-sample, the "
             "cross-validated one scores each sequence with the set its fold chose on the others. Image "
             f"detectors ran once per frame ({DETECTOR_THREADS} thread), their detections cached in this folder.",
             "", "| detector (scores) | sequences | defaults, in-sample HOTA / IDF1 / IDSW | cross-validated best "
             "HOTA / IDF1 / IDSW | best − defaults (HOTA) | each fold's choice (held out: set) |",
             "|---|---|---|---|---|---|"]
    for row in rows:
        names = ", ".join(row["sequences"])
        if "skipped" in row:
            lines.append(f"| {row['label']} | {names} | skipped: {row['skipped']} | | | |")
            continue
        folds = "; ".join(f"{f['held_out']}: `{_describe(f['chosen'])}`" for f in row["folds"])
        lines.append(f"| {row['label']} | {names} | {_cells(row['defaults'])} | {_cells(row['cross_validated'])} | "
                     f"{row['best_minus_defaults_hota']:+.1f} | {folds} |")
    return "\n".join(lines) + "\n"


def per_detector(shared: Path, out: Path, config: TrackerConfig, budget: int = DEFAULT_BUDGET,
                 seed: int = DEFAULT_SEED, rows: list[DetectorRow] | None = None) -> tuple[str, dict]:
    """Run the section (``cnn-fct-lab bench --only per_detector``); return its markdown and its data.

    Parameters
    ----------
    shared : the shared folder; its sequences make the rows when ``rows`` is not given
    out : the bench's folder; the section writes into ``out/per_detector``
    config : the tracker parameters the candidates override (the bench's, the dataclass defaults by default)
    budget, seed : grid points tried besides the defaults, and the seed of their sample
    rows : the detectors and their sequences (default: :func:`shared_rows`)
    """
    if budget < 0:
        raise ValueError(f"per_detector: budget must be >= 0, got {budget}")
    if rows is None:
        if not (Path(shared) / "data").is_dir():
            reason = f"shared data not found at {shared} (pass --shared or set CNN_FCT_SHARED)"
            return (f"#### One default set across detectors (issue 23 §2)\n\nSkipped: {reason}.\n",
                    {"skipped": reason})
        rows = shared_rows(Path(shared))
    results = [score_row(row, Path(out) / "per_detector", config, budget, seed) for row in rows]
    return table(results, budget, seed), {"budget": budget, "seed": seed, "rows": results}

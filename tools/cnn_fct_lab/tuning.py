# SPDX-License-Identifier: Apache-2.0
"""Leave-one-sequence-out choice of tracker parameters (``cnn-fct-lab tune``).

Every candidate parameter set is tracked and scored once per sequence; then, for each sequence
in turn, the candidate with the best combined score on the *other* sequences is chosen and
scored on the held-out one. The held-out scores, combined as TrackEval combines a benchmark,
are the cross-validated numbers: what the protocol is worth on a sequence it never saw. The
parameter set to ship is the most robust one over all sequences (the smallest worst-case loss
against each sequence's best candidate), not the best in-sample.
"""

from __future__ import annotations

import itertools
import json
import logging
import os
import platform
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.data.evaluation import combine, evaluate
from cnn_fct_tracker.core.data.mot import (
    MotSequence,
    SequenceWithDetections,
    atomic_write_text,
    check_output,
    write_results,
)
from cnn_fct_tracker.core.runtime.pipeline import track_sequence
from cnn_fct_tracker.core.tracking.tracker import TrackerConfig
from cnn_fct_tracker.progress import progress

LOGGER = logging.getLogger(__name__)

#: The detections-only search space: the parameters that decide births, deaths and matches.
DEFAULT_GRID: dict[str, tuple] = {
    "high_score_threshold": (0.5, 0.6, 0.7),
    "new_track_score_threshold": (0.6, 0.7, 0.8),
    "max_age_seconds": (1.0, 2.0, 3.0),
    "min_hits": (2, 3),
    "gate_threshold": (6.0, 9.4877),
    "first_match_iou": (0.1, 0.2, 0.3),
}
#: Metrics kept in the report (fractions in [0, 1], IDSW a count).
REPORTED = ("HOTA", "IDF1", "MOTA", "AssA", "DetA", "IDSW")


@dataclass
class TuningReport:
    """Outcome of :func:`tune`; ``to_markdown`` and ``to_json`` give the report."""

    sequences: list[str]
    candidates: list[dict]
    per_sequence: list[dict[str, dict[str, float]]]  # [candidate][sequence] -> metrics
    folds: list[dict] = field(default_factory=list)
    cross_validated: dict[str, float] = field(default_factory=dict)
    in_sample: dict[str, dict] = field(default_factory=dict)
    shipped: dict = field(default_factory=dict)
    command: str = ""
    seconds: float = 0.0
    skipped: list[dict] = field(default_factory=list)
    shipped_config: TrackerConfig | None = None

    def to_json(self) -> str:
        fields = {k: v for k, v in self.__dict__.items() if k != "shipped_config"}
        return json.dumps(fields, indent=2, sort_keys=True, default=float)

    def to_markdown(self) -> str:
        """Return the fold table, the cross-validated and in-sample rows and the shipped choice."""
        def cells(metrics: dict[str, float]) -> str:
            return " | ".join(f"{metrics[m]:.0f}" if m == "IDSW" else f"{100 * metrics[m]:.1f}" for m in REPORTED)

        lines = ["# Leave-one-sequence-out tuning", "",
                 f"Command: `{self.command}`  ", f"Machine: {platform.node()} ({platform.machine()}, "
                 f"{os.cpu_count()} cores), Python {platform.python_version()}, numpy {np.__version__}; "
                 f"{len(self.candidates)} candidates x {len(self.sequences)} sequences in {self.seconds:.0f} s "
                 f"({len(self.skipped)} invalid grid points skipped).", "",
                 "## Folds (chosen on the other sequences, scored on the held-out one)", "",
                 "| held out | chosen | " + " | ".join(REPORTED) + " | defaults on it: HOTA / IDF1 / IDSW |",
                 "|---" * (len(REPORTED) + 3) + "|"]
        for fold in self.folds:
            base = fold["defaults_held_out"]
            lines.append(f"| {fold['held_out']} | `{_describe(fold['chosen'])}` | {cells(fold['held_out_metrics'])} | "
                         f"{100 * base['HOTA']:.1f} / {100 * base['IDF1']:.1f} / {base['IDSW']:.0f} |")
        lines += ["", "## Combined over the sequences", "", "| protocol | " + " | ".join(REPORTED) + " |",
                  "|---" * (len(REPORTED) + 1) + "|",
                  f"| **cross-validated** (each sequence with its fold's choice) | {cells(self.cross_validated)} |"]
        for name, row in self.in_sample.items():
            lines.append(f"| in-sample: {name} (`{_describe(row['overrides'])}`) | {cells(row['metrics'])} |")
        lines += ["", f"Shipped: `{_describe(self.shipped.get('overrides', {}))}`, chosen by "
                      f"{self.shipped.get('folds_choosing_it', 0)} of {len(self.folds)} folds (worst loss against a "
                      f"sequence's best candidate: {100 * self.shipped.get('worst_loss', 0.0):.1f} HOTA). The "
                      "in-sample rows are optimistic: they were chosen on the sequences they are scored on.", ""]
        return "\n".join(lines)


def _describe(overrides: dict) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted(overrides.items())) or "defaults"


def candidates_from_grid(grid: dict[str, tuple], budget: int, seed: int) -> list[dict]:
    """Return the candidate override sets: the defaults first, then the grid (a seeded sample of ``budget``).

    Parameters
    ----------
    grid : dict
        Dotted parameter name -> values to try.
    budget : int
        How many grid points to try besides the defaults; 0 tries them all.
    seed : int
        Seeds the sample, so the same command tries the same candidates.
    """
    if budget < 0:
        raise ValueError(f"tune: budget must be >= 0, got {budget}")
    names = sorted(grid)
    points = [dict(zip(names, values)) for values in itertools.product(*(grid[n] for n in names))]
    if budget and budget < len(points):
        chosen = np.random.default_rng(seed).choice(len(points), size=budget, replace=False)
        points = [points[i] for i in sorted(chosen)]
    return [{}] + points


class UnknownParameterError(ValueError):
    """A grid names a parameter the tracker does not have."""


def _config(base: TrackerConfig, overrides: dict) -> TrackerConfig:
    values = config_io.flatten(base)
    unknown = sorted(set(overrides) - set(values))
    if unknown:
        raise UnknownParameterError(config_io.unknown_keys_message("tune grid", unknown, sorted(values)))
    values.update(overrides)
    return config_io.build(TrackerConfig, values)


def detect_once(sequence_dirs: list[Path], detector_config, out_dir: Path) -> dict[str, Path]:
    """Run an image detector over every sequence once; return the det.txt written for each, by name.

    Every candidate then tracks the same detections, and the detector's cost is paid once, not per candidate.
    """
    from cnn_fct_tracker.core.detection.detection_routing import FrameDetector

    detect = FrameDetector(detector_config)  # a bad model fails here, before any frame
    files = {}
    for root in sequence_dirs:
        sequence = MotSequence(root)
        lines = []
        with progress(sequence.info.length, f"detect {sequence.name}") as bar:
            for frame, image in sequence.frames(1, sequence.info.length):
                found = detect(image)
                lines += [f"{frame},-1,{b[0]:.2f},{b[1]:.2f},{b[2]:.2f},{b[3]:.2f},{score:.5f}\n"
                          for b, score in zip(found.boxes_tlwh, found.scores)]
                bar.update()
        files[sequence.name] = out_dir / "detections" / f"{sequence.name}.txt"
        files[sequence.name].parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(files[sequence.name], "".join(lines))
    return files


def tune(sequence_dirs: list[Path], out_dir: Path, base: TrackerConfig | None = None,
         grid: dict[str, tuple] | None = None, budget: int = 40, seed: int = 0, objective: str = "HOTA",
         command: str = "", detections: dict[str, Path] | None = None) -> TuningReport:
    """Score every candidate on every sequence, then choose leave-one-sequence-out.

    Parameters
    ----------
    sequence_dirs : list of Path
        MOTChallenge sequences with ``det/det.txt`` and ground truth (at least two).
    out_dir : Path
        Result files go to ``out_dir/runs/<candidate>/<sequence>.txt``.
    base : TrackerConfig, optional
        The configuration the candidates override (the shipped defaults when not given).
    grid, budget, seed
        See :func:`candidates_from_grid`.
    objective : str
        Combined metric a fold maximises (``HOTA`` or ``IDF1``).
    detections : dict, optional
        Sequence name -> det.txt to track instead of the sequence's own (see :func:`detect_once`).
    """
    if len(sequence_dirs) < 2:
        raise ValueError(f"tune: leave-one-out needs at least two sequences, got {len(sequence_dirs)}")
    if objective not in ("HOTA", "IDF1"):
        raise ValueError(f"tune: objective must be HOTA or IDF1, got {objective!r}")
    base = base or TrackerConfig()
    candidates, configs, skipped = [], [], []
    for overrides in candidates_from_grid(grid or DEFAULT_GRID, budget, seed):  # all checked before any work
        try:
            configs.append(_config(base, overrides))
            candidates.append(overrides)
        except UnknownParameterError:
            raise
        except ValueError as error:
            if not overrides:
                raise
            skipped.append({"overrides": overrides, "reason": str(error)})  # e.g. low above high threshold
    if len(candidates) < 2:
        raise ValueError(f"tune: the grid gives no valid candidate besides the defaults ({skipped[:1]})")
    sequences = [MotSequence(d) for d in sequence_dirs]
    if detections:
        sequences = [SequenceWithDetections(s.root, detections[s.name]) if s.name in detections else s
                     for s in sequences]
    names = [s.name for s in sequences]
    started = time.perf_counter()
    raw, per_sequence = [], []
    best_hota = float("-inf")
    # One trial = one candidate tracked on every sequence and scored; the bar draws only on a terminal.
    with progress(len(configs), "tune", unit="trial") as bar:
        for index, config in enumerate(configs):
            files = []
            for sequence in sequences:
                path = out_dir / "runs" / f"{index:03d}" / f"{sequence.name}.txt"
                path.parent.mkdir(parents=True, exist_ok=True)
                write_results(path, track_sequence(sequence, config).rows)
                files.append(path)
            result = evaluate([s.root for s in sequences], files)
            raw.append(result.raw)
            per_sequence.append({n: result.metrics[n] for n in names})
            hota = 100 * result.metrics.get("COMBINED", result.metrics[names[0]])["HOTA"]
            LOGGER.info("candidate %d/%d %s: HOTA %.2f", index + 1, len(configs), _describe(candidates[index]), hota)
            best_hota = max(best_hota, hota)
            bar.set_postfix(best_HOTA=f"{best_hota:.2f}")
            bar.update()
    report = TuningReport(names, candidates, per_sequence, command=command, skipped=skipped)
    held_out_raw = []
    for held_out in names:
        training = [n for n in names if n != held_out]
        scores = [combine([raw[c][n] for n in training])[objective] for c in range(len(configs))]
        chosen = int(np.argmax(scores))  # ties: the earlier candidate, the defaults first
        held_out_raw.append(raw[chosen][held_out])
        report.folds.append({"held_out": held_out, "chosen": candidates[chosen], "training_score": scores[chosen],
                             "held_out_metrics": _pick(per_sequence[chosen][held_out]),
                             "defaults_held_out": _pick(per_sequence[0][held_out])})
    report.cross_validated = _pick(combine(held_out_raw))
    combined = [combine([raw[c][n] for n in names]) for c in range(len(configs))]
    best = int(np.argmax([m[objective] for m in combined]))
    # Shipped: the candidate most folds chose (what the protocol keeps picking carries over); ties go to
    # the smallest worst-case HOTA loss against each sequence's best candidate, then to the combined score.
    hota = np.array([[per_sequence[c][n]["HOTA"] for n in names] for c in range(len(configs))])
    worst_loss = (hota.max(axis=0)[None, :] - hota).max(axis=1)
    votes = np.array([sum(f["chosen"] == candidates[c] for f in report.folds) for c in range(len(configs))])
    shipped = int(np.lexsort((-np.array([m[objective] for m in combined]), worst_loss, -votes))[0])
    report.in_sample = {"defaults": {"overrides": {}, "metrics": _pick(combined[0])},
                        "best": {"overrides": candidates[best], "metrics": _pick(combined[best])},
                        "shipped choice": {"overrides": candidates[shipped], "metrics": _pick(combined[shipped])}}
    report.shipped = {"overrides": candidates[shipped], "folds_choosing_it": int(votes[shipped]),
                      "worst_loss": float(worst_loss[shipped])}
    report.shipped_config = configs[shipped]
    report.seconds = time.perf_counter() - started
    return report


def load_grid(path: Path) -> dict[str, tuple]:
    """Read a search space: a YAML mapping of dotted tracker parameter names to lists of values."""
    import yaml

    if not path.is_file():
        raise FileNotFoundError(f"tune grid not found: {path}")
    try:
        document = yaml.safe_load(path.read_text(encoding="utf-8"))
    except yaml.YAMLError as error:
        raise ValueError(f"{path}: not valid YAML ({error})") from error
    if not isinstance(document, dict) or not document:
        raise ValueError(f"{path}: expected a mapping of parameter names to lists of values")
    grid = {}
    for name, values in document.items():
        values = values if isinstance(values, list) else [values]
        if not values or any(isinstance(v, (dict, list)) or v is None for v in values):
            raise ValueError(f"{path}: {name}: expected a list of numbers or booleans, got {values!r}")
        grid[str(name)] = tuple(values)
    return grid


def _pick(metrics: dict[str, float]) -> dict[str, float]:
    return {m: float(metrics[m]) for m in REPORTED}


def run_tuning(sequences: list[Path], out_dir: Path, *, params_file: Path | None = None,
               components: str | None = None, reid_model: str | None = None, overrides: Sequence[str] = (),
               detector: str = "public", model: str | None = None, detector_overrides: Sequence[str] = (),
               grid_path: Path | None = None, budget: int = 40, seed: int = 0, objective: str = "HOTA",
               preset_out: Path | None = None, command: str = "cnn-fct-lab tune") -> TuningReport:
    """Tune (``cnn-fct-lab tune``): write ``report.md`` and ``report.json`` to ``out_dir``; return the report.

    Parameters
    ----------
    sequences : MotChallenge sequence folders with ground truth
    params_file, components, reid_model, overrides : the tracker parameters the candidates start from, as
        :func:`cnn_fct_tracker.core.config_io.tracker_config_from` reads them
    detector, model, detector_overrides : the detections tracked (``public``: each sequence's det/det.txt), as
        :func:`cnn_fct_tracker.core.config_io.detector_config_from` reads them; others are detected once, here
    grid_path : YAML mapping of parameter -> values (None: :data:`DEFAULT_GRID`)
    budget, seed, objective : as in :func:`tune`
    preset_out : if set, the shipped choice is written there as a params file (``tracker_node`` section)
    command : the command line, recorded in the report

    Raises
    ------
    ValueError
        A bad parameter, grid or destination, before any tracking.
    """
    sequence_dirs = [Path(p) for p in sequences]
    base = config_io.tracker_config_from(params_file, components, reid_model, overrides)
    detector_config = config_io.detector_config_from(params_file, detector, model, detector_overrides)
    grid = load_grid(Path(grid_path)) if grid_path else None
    out_dir = Path(out_dir)
    inputs = [*sequence_dirs] + ([Path(params_file)] if params_file else [])
    for path in [out_dir / "report.md", out_dir / "report.json"] + ([Path(preset_out)] if preset_out else []):
        check_output(path, inputs)  # before hours of work, not after
    out_dir.mkdir(parents=True, exist_ok=True)
    detections = detect_once(sequence_dirs, detector_config, out_dir) if detector_config.backend != "public" else None
    report = tune(sequence_dirs, out_dir, base, grid, budget, seed, objective, command=command,
                  detections=detections)
    atomic_write_text(out_dir / "report.md", report.to_markdown())
    atomic_write_text(out_dir / "report.json", report.to_json() + "\n")
    if preset_out:
        cv = report.cross_validated
        header = (f"# Tracker parameters chosen by leave-one-sequence-out tuning:\n#   {report.command}\n"
                  f"# cross-validated on {', '.join(report.sequences)}: HOTA {100 * cv['HOTA']:.1f}, "
                  f"IDF1 {100 * cv['IDF1']:.1f}, IDSW {cv['IDSW']:.0f}\n")
        atomic_write_text(preset_out, config_io.params_file_text({"tracker_node": report.shipped_config}, header))
    return report

# SPDX-License-Identifier: Apache-2.0
"""MOTChallenge evaluation through TrackEval (HOTA, CLEAR, Identity), the official implementation.

TrackEval wants a fixed folder layout; :func:`evaluate` builds it in a temporary folder, so any
sequence folder and any result file can be scored. Every file is first read with the package's
strict parser (:mod:`.mot`: numbers only, frames in 1..seqLength, integer IDs unique within a
frame), so a malformed file is an error naming its file and line, never a TrackEval traceback.
TrackEval gets clean copies: IDs renumbered densely (it allocates arrays by the largest ID; the
metrics do not depend on the numbering), every result with 10 columns, and folders named by
position, not by the seqinfo ``name``. MOTChallenge preprocessing
applies to 9-column (MOT16/17) ground truth: only pedestrians with consider=1 count, and
predictions matched to distractor classes are removed. MOT15 ground truth (10 columns) has
no classes; there only zero-marked rows are ignored, as in TrackEval's MOT15 benchmark.
"""

from __future__ import annotations

import contextlib
import io
import json
import logging
import os
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .mot import MotFormatError, MotSequence, atomic_write_text, check_ids, parse_table

LOGGER = logging.getLogger(__name__)

#: Metrics reported per sequence, in table order: (key, TrackEval metric family, TrackEval field).
METRICS: tuple[tuple[str, str, str], ...] = (
    ("HOTA", "HOTA", "HOTA"), ("DetA", "HOTA", "DetA"), ("AssA", "HOTA", "AssA"),
    ("MOTA", "CLEAR", "MOTA"), ("MOTP", "CLEAR", "MOTP"), ("IDF1", "Identity", "IDF1"),
    ("IDSW", "CLEAR", "IDSW"), ("FP", "CLEAR", "CLR_FP"), ("FN", "CLEAR", "CLR_FN"),
    ("Frag", "CLEAR", "Frag"), ("MT", "CLEAR", "MT"), ("ML", "CLEAR", "ML"),
    ("Recall", "CLEAR", "CLR_Re"), ("Precision", "CLEAR", "CLR_Pr"),
)
COUNT_METRICS = {"IDSW", "FP", "FN", "Frag", "MT", "ML"}
COMBINED = "COMBINED"


@dataclass(frozen=True)
class EvaluationResult:
    """Metrics per sequence plus the combined row (key :data:`COMBINED`).

    ``metrics[seq][name]`` is a float; fractions in [0, 1] (HOTA, MOTA, ...) and counts as floats.
    """

    metrics: dict[str, dict[str, float]]
    #: TrackEval's per-sequence results (``raw[seq][family]``), for :func:`combine`; not serialised.
    raw: dict[str, dict[str, dict]] = field(default_factory=dict, repr=False, compare=False)

    def to_json(self) -> str:
        return json.dumps(self.metrics, indent=2, sort_keys=True)

    def to_markdown(self) -> str:
        """Return a table with one row per sequence; fractions as percentages with one decimal."""
        names = [m[0] for m in METRICS]
        lines = ["| sequence | " + " | ".join(names) + " |", "|---" * (len(names) + 1) + "|"]
        for seq, values in self.metrics.items():
            cells = [f"{values[n]:.0f}" if n in COUNT_METRICS else f"{100 * values[n]:.1f}" for n in names]
            lines.append(f"| {seq} | " + " | ".join(cells) + " |")
        return "\n".join(lines) + "\n"


def _clean_copy(source: Path, destination: Path, columns: tuple[int, ...], max_frame: int) -> int:
    """Parse ``source`` strictly and write it for TrackEval with dense IDs; return its column count."""
    table, line_numbers = parse_table(source, columns, max_frame)
    check_ids(source, table, line_numbers)
    width = table.shape[1] if len(table) else columns[0]
    if len(table):
        table = table.copy()
        table[:, 1] = np.unique(table[:, 1], return_inverse=True)[1] + 1
        if columns[0] == 6 and width < 10:  # results of 6, 7 or 9 columns: score 1, 3D columns -1
            padded = np.full((len(table), 10), -1.0)
            padded[:, 6] = 1.0
            padded[:, :width] = table
            table, width = padded, 10

    def cell(value: float) -> str:
        # Integers as integers (TrackEval casts ID and class columns with int()), other values exactly.
        return str(int(value)) if value.is_integer() else repr(value)

    text = "".join(",".join(cell(v) for v in row) + "\n" for row in table.tolist())
    destination.write_text(text, encoding="utf-8")
    return width


def evaluate(sequence_dirs: list[os.PathLike | str], result_files: list[os.PathLike | str]) -> EvaluationResult:
    """Score result files against the ground truth of their sequences.

    Parameters
    ----------
    sequence_dirs : list of paths
        MOTChallenge sequence folders (``seqinfo.ini`` and ``gt/gt.txt``).
    result_files : list of paths
        One MOTChallenge result file per sequence, in the same order.
    """
    if len(sequence_dirs) != len(result_files) or not sequence_dirs:
        raise ValueError(f"evaluate: need one result file per sequence, got {len(sequence_dirs)} "
                         f"sequences and {len(result_files)} result files")
    with contextlib.redirect_stdout(io.StringIO()):  # its import prints about optional datasets to stdout
        import trackeval  # imported here: heavy, and only evaluation needs it

    sequences = [MotSequence(d) for d in sequence_dirs]
    for seq in sequences:
        if not seq.gt_path.is_file():
            raise MotFormatError(seq.gt_path, "ground truth not found")
    names = [s.name for s in sequences]
    if len(set(names)) != len(names):
        raise ValueError(f"evaluate: sequence names must be unique, got {names}")
    # TrackEval's folders are named by position: a seqinfo name is never used as a path.
    keys = [f"seq{k:04d}" for k in range(len(sequences))]

    with tempfile.TemporaryDirectory(prefix="cnn_fct_eval_") as work:
        work_path = Path(work)
        gt_root = work_path / "gt"
        tracker_root = work_path / "trackers" / "cnn_fct" / "data"
        tracker_root.mkdir(parents=True)
        benchmarks = set()
        for key, seq, result in zip(keys, sequences, result_files):
            result = Path(result)
            if not result.is_file():
                raise MotFormatError(result, "result file not found")
            (gt_root / key / "gt").mkdir(parents=True)
            gt_columns = _clean_copy(seq.gt_path, gt_root / key / "gt" / "gt.txt", (9, 10), seq.info.length)
            benchmarks.add("MOT15" if gt_columns == 10 else "MOT17")
            _clean_copy(result, tracker_root / f"{key}.txt", (6, 7, 9, 10), seq.info.length)
        if len(benchmarks) > 1:
            raise ValueError("evaluate: cannot combine MOT15 (10-column) and MOT17 (9-column) ground truth in "
                             "one call")
        dataset_config = {
            "GT_FOLDER": str(gt_root), "TRACKERS_FOLDER": str(work_path / "trackers"),
            "TRACKERS_TO_EVAL": ["cnn_fct"], "BENCHMARK": benchmarks.pop(), "SKIP_SPLIT_FOL": True,
            "SEQ_INFO": {key: s.info.length for key, s in zip(keys, sequences)}, "PRINT_CONFIG": False,
            "OUTPUT_FOLDER": str(work_path / "out"),
        }
        eval_config = trackeval.Evaluator.get_default_eval_config()
        eval_config.update({"USE_PARALLEL": False, "PRINT_RESULTS": False, "PRINT_ONLY_COMBINED": False,
                            "PRINT_CONFIG": False, "TIME_PROGRESS": False, "DISPLAY_LESS_PROGRESS": True,
                            "OUTPUT_SUMMARY": False, "OUTPUT_DETAILED": False, "PLOT_CURVES": False,
                            "OUTPUT_EMPTY_CLASSES": False, "BREAK_ON_ERROR": True, "LOG_ON_ERROR": None})
        # TrackEval prints progress to stdout; keep it in the log instead.
        captured = io.StringIO()
        try:
            with contextlib.redirect_stdout(captured):
                evaluator = trackeval.Evaluator(eval_config)
                dataset = trackeval.datasets.MotChallenge2DBox(dataset_config)
                metric_objects = [trackeval.metrics.HOTA(), trackeval.metrics.CLEAR(),
                                  trackeval.metrics.Identity()]
                raw, _ = evaluator.evaluate([dataset], metric_objects)
        except trackeval.utils.TrackEvalException as error:
            # The files were checked above; should TrackEval still refuse one, say so in one line.
            raise ValueError(f"evaluate: TrackEval refused {[str(r) for r in result_files]}: {error}") from None
        LOGGER.debug("TrackEval output:\n%s", captured.getvalue())

    per_sequence = raw["MotChallenge2DBox"]["cnn_fct"]
    rows = list(zip(names, keys)) + ([(COMBINED, "COMBINED_SEQ")] if len(names) > 1 else [])
    metrics = {name_of_row: _row(per_sequence[key]["pedestrian"]) for name_of_row, key in rows}
    sequence_raw = {name: {family: per_sequence[key]["pedestrian"][family] for family in _FAMILIES}
                    for name, key in zip(names, keys)}
    return EvaluationResult(metrics, sequence_raw)


_FAMILIES = ("HOTA", "CLEAR", "Identity")


def _row(source: dict[str, dict]) -> dict[str, float]:
    row = {}
    for name, family, key in METRICS:
        value = source[family][key]
        row[name] = float(np.mean(value)) if np.ndim(value) else float(value)
    return row


def combine(sequence_results: list[dict[str, dict]]) -> dict[str, float]:
    """Return the combined metrics of per-sequence results, as TrackEval combines a benchmark's sequences.

    Parameters
    ----------
    sequence_results : list of ``EvaluationResult.raw[seq]``
        From any calls to :func:`evaluate` (e.g. each held-out sequence scored with the parameters
        its fold chose): HOTA sums its counts and weights AssA by true positives, CLEAR and Identity sum.
    """
    if not sequence_results:
        raise ValueError("combine: no sequence results given")
    import trackeval

    quiet = {"PRINT_CONFIG": False}
    metric_objects = {"HOTA": trackeval.metrics.HOTA(quiet), "CLEAR": trackeval.metrics.CLEAR(quiet),
                      "Identity": trackeval.metrics.Identity(quiet)}
    return _row({family: metric.combine_sequences({f"seq{k}": r[family] for k, r in enumerate(sequence_results)})
                 for family, metric in metric_objects.items()})


def write_evaluation(result: EvaluationResult, json_path: os.PathLike | str,
                     markdown_path: os.PathLike | str | None = None) -> None:
    """Write the metrics as JSON (and optionally markdown), atomically."""
    atomic_write_text(json_path, result.to_json() + "\n")
    if markdown_path is not None:
        atomic_write_text(markdown_path, result.to_markdown())

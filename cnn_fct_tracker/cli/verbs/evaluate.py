# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct eval``: HOTA, CLEAR and Identity metrics of result files (TrackEval)."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...core.data.mot import MotSequence, check_output
from ..options import sequence_inputs

HELP = "HOTA/CLEAR/Identity metrics with TrackEval"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("sequences", type=Path, nargs="+")
    parser.add_argument("--results", type=Path, nargs="+", required=True,
                        help="one result file per sequence, or a folder holding SEQNAME.txt files")
    parser.add_argument("--json", type=Path, default=None)
    parser.add_argument("--markdown", type=Path, default=None)


def result_files(sequences: list[MotSequence], results: list[Path]) -> list[Path]:
    """Return one result file per sequence: ``results`` itself, or ``SEQNAME.txt`` of its one folder."""
    if len(results) == 1 and results[0].is_dir():
        return [results[0] / f"{s.name}.txt" for s in sequences]
    return results


def run(args: argparse.Namespace) -> int:
    """Score; write the JSON (and markdown) if asked; print the table."""
    from ...core.data.evaluation import evaluate, write_evaluation

    sequences = [MotSequence(p) for p in args.sequences]
    results = result_files(sequences, args.results)
    if args.markdown and not args.json:
        raise ValueError("--markdown needs --json as well")
    inputs = [path for s in sequences for path in sequence_inputs(s)] + list(results)
    for option, path in (("--json", args.json), ("--markdown", args.markdown)):
        if path is not None:
            check_output(path, inputs, what=option)
    if args.json and args.markdown and Path(args.json).resolve() == Path(args.markdown).resolve():
        raise ValueError(f"--json and --markdown are the same file {args.json}")
    evaluation = evaluate([s.root for s in sequences], results)
    if args.json:
        write_evaluation(evaluation, args.json, args.markdown)
    print(evaluation.to_markdown(), end="")
    return 0

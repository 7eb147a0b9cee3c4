# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab tune``: choose tracker parameters leave-one-sequence-out; writes report.md and report.json."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cnn_fct_tracker.cli.options import add_tracker_options

from .. import tuning

HELP = "choose tracker parameters leave-one-sequence-out; writes report.md/json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("sequences", nargs="+", help="MOTChallenge sequence folders with det/det.txt and gt")
    parser.add_argument("--out-dir", type=Path, default=Path("tune_output"))
    add_tracker_options(parser)  # the parameters the candidates start from, and the detections they track
    parser.add_argument("--grid", default=None, help="YAML mapping of parameter -> values (default: the built-in one)")
    parser.add_argument("--budget", type=int, default=40, help="grid points tried besides the defaults (0: all)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--objective", choices=("HOTA", "IDF1"), default="HOTA")
    parser.add_argument("--preset-out", type=Path, default=None,
                        help="write the shipped choice as a params file (tracker_node section)")


def run(args: argparse.Namespace) -> int:
    """Tune; print the report."""
    report = tuning.run_tuning(
        [Path(p) for p in args.sequences], args.out_dir, params_file=args.config, components=args.components,
        reid_model=args.reid_model, overrides=args.set or [], detector=args.detector, model=args.model,
        detector_overrides=args.detector_set or [], grid_path=args.grid, budget=args.budget, seed=args.seed,
        objective=args.objective, preset_out=args.preset_out, command=" ".join(["cnn-fct-lab"] + sys.argv[1:]))
    print(report.to_markdown())
    return 0

# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab bench``: our tracker against ByteTrack, OC-SORT and SORT; writes report.md and report.json."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from cnn_fct_tracker.cli.options import default_config

from .. import benchmark

HELP = "benchmark against ByteTrack, OC-SORT and SORT; writes report.md/json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("--shared", default=os.environ.get("CNN_FCT_SHARED", "../shared"))
    parser.add_argument("--out-dir", type=Path, default=Path("bench_output"))
    parser.add_argument("--bench-python", default=None, help="python of the environment with the peers installed")
    parser.add_argument("--config", type=Path, default=default_config())
    parser.add_argument("--frames", type=int, default=None, help="only the first frames of the MOT17 sequences")
    parser.add_argument("--image-frames", type=int, default=None, help="only the first frames of image sequences")
    parser.add_argument("--only", default=None, metavar="SECTIONS",
                        help="comma-separated subset of " + ",".join(benchmark.SECTIONS)
                             + " (default: all); e.g. --only scale for the tracker scale curve alone")
    parser.add_argument("--budget", type=int, default=benchmark.DEFAULT_BUDGET,
                        help="per_detector: grid points tried besides the defaults (0: the whole grid)")
    parser.add_argument("--seed", type=int, default=benchmark.DEFAULT_SEED,
                        help="per_detector: seed of the sample of grid points")
    parser.add_argument("--plots-from", type=Path, default=None, metavar="REPORT.json",
                        help="run nothing: draw the headline plots (HOTA/IDF1/IDSW, ours vs the peers) of a saved "
                             "report.json beside it and link them from the report .md of the same name")


def run(args: argparse.Namespace) -> int:
    """Run the benchmark (or only redraw the plots of a saved one); print what was written."""
    if args.plots_from is not None:
        for path in benchmark.plots_from_report(args.plots_from):
            print(path)
        return 0
    print(benchmark.bench(Path(args.shared), args.out_dir, bench_python=args.bench_python, params_file=args.config,
                          frames=args.frames, image_frames=args.image_frames, only=args.only,
                          command=" ".join(["cnn-fct-lab"] + sys.argv[1:]), budget=args.budget, seed=args.seed))
    return 0

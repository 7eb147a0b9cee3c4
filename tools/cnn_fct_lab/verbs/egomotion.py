# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab egomotion``: robot-motion synthetic scenes tracked detections-only, per motion kind and candidate."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from cnn_fct_tracker.core.data.ego_motion import EGO_MOTIONS

from .. import egomotion

HELP = "track driving / turning / shaking robot-camera scenes (FRCNN-like detections) with candidate parameters"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("--out-dir", type=Path, default=Path("egomotion_output"))
    parser.add_argument("--motions", default=",".join(EGO_MOTIONS), help=f"comma list of {', '.join(EGO_MOTIONS)}")
    parser.add_argument("--seeds", default="1,2,3", help="comma list; one scene per motion and seed "
                        "(odd seeds at 30 FPS, even at 25)")
    parser.add_argument("--frames", type=int, default=300, help="frames per scene")
    parser.add_argument("--preset", type=Path, default=None,
                        help="params file a 'preset' candidate starts from (default config/mot17_public.yaml)")
    parser.add_argument("--measure-noise", nargs="+", type=Path, default=None, metavar="SEQ",
                        help="only measure these sequences' detections against their ground truth (jitter, "
                             "recall by visibility, scores), as the scenes' detection noise models them")
    parser.add_argument("--candidate", action="append", default=None, metavar="NAME:BASE[:KEY=VALUE,...]",
                        help="a candidate (BASE defaults or preset); repeat; default: the built-in list")


def run(args: argparse.Namespace) -> int:
    """Generate, track and print the per-motion tables (or, with --measure-noise, the noise table)."""
    if args.measure_noise:
        missing = [str(p) for p in args.measure_noise if not (p / "gt" / "gt.txt").is_file()]
        if missing:
            raise ValueError(f"--measure-noise: no gt/gt.txt in {', '.join(missing)}")
        print(egomotion.noise_table(args.measure_noise))
        return 0
    try:
        seeds = [int(s) for s in args.seeds.split(",") if s.strip()]
    except ValueError:
        raise ValueError(f"--seeds: expected a comma list of integers, got {args.seeds!r}") from None
    if not 2 <= args.frames <= 100_000:
        raise ValueError(f"--frames must be in [2, 100000], got {args.frames}")
    candidates = dict(egomotion.parse_candidate(c) for c in args.candidate) if args.candidate else None
    report = egomotion.run_egomotion(args.out_dir, [m.strip() for m in args.motions.split(",") if m.strip()],
                                     seeds, args.frames, candidates, args.preset,
                                     command=" ".join(["cnn-fct-lab"] + sys.argv[1:]))
    print(report.to_markdown())
    return 0

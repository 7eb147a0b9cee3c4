# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct synth``: generate a synthetic MOTChallenge sequence."""

from __future__ import annotations

import argparse
from pathlib import Path

from ...core.data.mot import check_output
from ...core.data.synth import SCENARIOS, SynthConfig, generate
from ..options import terminate_as_exit

HELP = "generate a synthetic MOTChallenge sequence"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("out_dir", type=Path)
    parser.add_argument("--name", default="SYNTH-01")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--frames", type=int, default=150)
    parser.add_argument("--width", type=int, default=640)
    parser.add_argument("--height", type=int, default=480)
    parser.add_argument("--fps", type=float, default=25.0)
    parser.add_argument("--walkers", type=int, default=5)
    parser.add_argument("--scenarios", default="all", help=f"comma list of {','.join(SCENARIOS)}, or all, or ''")
    parser.add_argument("--det-noise", type=float, default=0.03)
    parser.add_argument("--det-miss-rate", type=float, default=0.05)
    parser.add_argument("--det-false-positives", type=float, default=0.3)


def run(args: argparse.Namespace) -> int:
    """Write the sequence; print its folder."""
    scenarios = tuple(s for s in args.scenarios.split(",") if s) if args.scenarios != "all" else SCENARIOS
    config = SynthConfig(name=args.name, seed=args.seed, num_frames=args.frames, width=args.width,
                         height=args.height, frame_rate=args.fps, num_walkers=args.walkers, scenarios=scenarios,
                         det_position_noise=args.det_noise, det_miss_rate=args.det_miss_rate,
                         det_false_positives=args.det_false_positives)
    check_output(Path(args.out_dir) / config.name, folder=True, what="synth output")
    with terminate_as_exit():
        root = generate(config, args.out_dir)
    print(root)
    return 0

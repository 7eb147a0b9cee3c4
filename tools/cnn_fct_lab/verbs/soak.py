# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab soak``: long runs, memory growth and latency drift (core tracker and live graph)."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from cnn_fct_tracker.cli.options import add_domain_option

from .. import soak

HELP = "long runs: memory growth and latency drift (core and live graph)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("--out-dir", type=Path, default=Path("soak_output"))
    parser.add_argument("--frames", type=int, default=10_000, help="frames through the core tracker")
    parser.add_argument("--live-frames", type=int, default=0, help="frames through the live graph (0: skip)")
    parser.add_argument("--rate-test", action="store_true",
                        help="also replay 300 frames of 640x480 at 30 FPS with 20 walkers through the live graph")
    add_domain_option(parser)


def run(args: argparse.Namespace) -> int:
    """Soak; print the result as JSON (also written to OUT_DIR/soak.json)."""
    result = soak.run_soak(args.out_dir, frames=args.frames, live_frames=args.live_frames, rate_test=args.rate_test,
                           domain_id=args.domain_id)
    print(json.dumps(result, indent=2))
    return 0

# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab robustness``: faults injected into a bag through the live graph, plus a core soak."""

from __future__ import annotations

import argparse
from pathlib import Path

from cnn_fct_tracker.cli.options import add_domain_option

from .. import robustness

HELP = "faults injected into a bag through the live graph, plus a core soak; writes robustness.md/json"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments."""
    parser.add_argument("--out-dir", type=Path, default=Path("robustness_output"))
    parser.add_argument("--soak-frames", type=int, default=10_000, help="frames through the core tracker (0: skip)")
    parser.add_argument("--no-live", action="store_true", help="skip the live fault-bag run")
    add_domain_option(parser)


def run(args: argparse.Namespace) -> int:
    """Run the checks; print the report's path; exit 1 if the graph did not survive the faults."""
    report, survived = robustness.run_robustness(args.out_dir, soak_frames=args.soak_frames, live=not args.no_live,
                                                 domain_id=args.domain_id)
    print(report)
    return 0 if survived else 1

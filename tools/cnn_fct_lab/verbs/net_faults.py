# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab net-faults``: network faults on the links between the hosts of a graph run, and their report."""

from __future__ import annotations

import argparse

from .. import net_faults

HELP = "packet loss, delay and a link down between the graph's hosts (root needed); prints the report"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add the verb's arguments (:func:`cnn_fct_lab.net_faults.add_arguments`)."""
    net_faults.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    """Run every fault; print the rows as JSON and the tables; exit 1 if a fault's run failed."""
    rows, netem = net_faults.run_net_faults(args.out_dir, frames=args.frames, fps=args.fps,
                                            dds_socket_bytes=args.dds_socket_bytes)
    print(net_faults.report_text(rows, netem))
    return 0 if net_faults.all_ran(rows) else 1

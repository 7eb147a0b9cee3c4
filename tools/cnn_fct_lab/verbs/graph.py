# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab graph``: ``cnn-fct graph`` with ``--hosts``, the graph spread over network-namespace hosts."""

from __future__ import annotations

import argparse

from cnn_fct_tracker.cli.options import one_process
from cnn_fct_tracker.cli.verbs import graph as runtime_graph
from cnn_fct_tracker.graph_processes import PIPELINE_NODES

from ..hosts import HostDeployment, HostsConfig

HELP = "run the node graph on a bag as processes, maybe across hosts (network namespaces), record the tracks"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``cnn-fct graph``'s arguments and ``--hosts``."""
    runtime_graph.add_arguments(parser)
    parser.add_argument("--hosts", default=None,
                        help="comma list of 1-3 host names (network namespaces, root needed): the camera host "
                             "(player, segmentation, detection), the compute host (tracker), the consumer host "
                             "(recorder); with two names the second runs tracker and recorder")


def run(args: argparse.Namespace) -> int:
    """Run the pipelines (across the hosts, if given); print the results and the bytes each host's link carried."""
    deployment, asked_one = None, one_process(args, elsewhere=True)  # one process only when asked for, on hosts
    if args.hosts is not None:
        hosts = [name.strip() for name in args.hosts.split(",")]
        HostsConfig(tuple(hosts))  # names checked before any work
        deployment = HostDeployment(hosts)
        if asked_one and "pipeline_process" not in deployment.placement:
            raise ValueError(f"--hosts {args.hosts} puts detection and tracking on different hosts: one process "
                             "cannot run on both (give one host, or --processes separate / auto)")
    runs = runtime_graph.run_pipelines(args, deployment)
    if deployment is not None:
        idle = set(PIPELINE_NODES) if asked_one else {"pipeline_process"}
        where = {host: [name for name, on in deployment.placement.items() if on == host and name not in idle]
                 for host in deployment.hosts}
        for host, link in runs[0].link_bytes.items():
            print(f"host {host} ({', '.join(where[host])}): its link carried {link.sent} bytes out, "
                  f"{link.received} bytes in")
    return 0

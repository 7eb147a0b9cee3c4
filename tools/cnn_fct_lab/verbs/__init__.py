# SPDX-License-Identifier: Apache-2.0
"""The verbs of ``cnn-fct-lab``, one module each: ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``."""

from . import bench, egomotion, graph, net_faults, robustness, soak, switches, tune

#: Verb name -> its module, in ``--help`` order.
VERBS = {
    "bench": bench,
    "tune": tune,
    "soak": soak,
    "robustness": robustness,
    "net-faults": net_faults,
    "graph": graph,
    "switches": switches,
    "egomotion": egomotion,
}

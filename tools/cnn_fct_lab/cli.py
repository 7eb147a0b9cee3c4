# SPDX-License-Identifier: Apache-2.0
"""The ``cnn-fct-lab`` command line: bench, tune, soak, robustness, net-faults and graph (across hosts).

The lab's tools beside the runtime's ``cnn-fct``: the benchmark against the peers, leave-one-sequence-out
tuning, long runs, fault injection through the live graph, network faults between hosts, and ``cnn-fct graph``
with ``--hosts`` (network namespaces of this machine as separate hosts; root needed). Options, outputs and exit
codes work as ``cnn-fct``'s (2: a refused input, named on one line).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence

from cnn_fct_tracker.cli import run_verbs

from .verbs import VERBS


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``cnn-fct-lab`` (the console script)."""
    return run_verbs("cnn-fct-lab", __doc__, VERBS, argv)


if __name__ == "__main__":
    sys.exit(main())

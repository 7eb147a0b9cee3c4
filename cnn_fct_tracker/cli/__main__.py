# SPDX-License-Identifier: Apache-2.0
"""``python -m cnn_fct_tracker.cli``: the ``cnn-fct`` command."""

import sys

from . import main

sys.exit(main())

# SPDX-License-Identifier: Apache-2.0
"""cnn_fct_lab: the project's lab, bench and tuning tools, beside (not inside) the ``cnn_fct_tracker`` runtime.

Network hosts on one machine (:mod:`.hosts`, :mod:`.impair_switch`, :mod:`.net_faults`), the benchmark against
the peers (:mod:`.benchmark`, :mod:`.scale_bench`), leave-one-sequence-out tuning (:mod:`.tuning`), long runs
(:mod:`.soak`) and fault injection (:mod:`.robustness`); the command line is ``cnn-fct-lab``. A robot installs
``cnn_fct_tracker`` only; this package and its heavier dependencies (matplotlib, the bench venv) stay here.
"""

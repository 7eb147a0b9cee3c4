# SPDX-License-Identifier: Apache-2.0
"""The swap guard (issue 23 §4) was judged by the protocol and removed: its keys are refused, naming where."""

import pytest

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig


@pytest.mark.parametrize("values, named", [
    ({"use_swap_guard": True}, "use_swap_guard was removed"),
    ({"swap_guard.margin": 0.3}, "swap_guard.margin: the swap_guard section was removed"),
])
def test_the_swap_guard_keys_are_refused_naming_the_report(values, named):
    with pytest.raises(ValueError) as error:
        config_io.build(TrackerConfig, values)
    assert named in str(error.value) and "docs/switches.md" in str(error.value) and "17128c0" in str(error.value)


def test_no_swap_guard_stage_or_key_is_left():
    assert not any(key.startswith(("use_swap_guard", "swap_guard")) for key in config_io.flatten(TrackerConfig()))
    assert "swap_guard" not in [stage.name for stage in Tracker(TrackerConfig(consensus_shift=True)).stages]

# SPDX-License-Identifier: Apache-2.0
"""The lab's soak on short runs: a warm-up that fits, or one clear refusal naming --frames (no KeyError)."""

import pytest
from cnn_fct_lab.cli import main as lab_main
from cnn_fct_lab.soak import core_soak


def test_a_short_core_soak_warms_up_on_half_its_frames():
    result = core_soak(40)
    assert result["frames"] == 40 and result["warmup"] == 20 and [row["frame"] for row in result["series"]] == [20, 40]
    assert result["latency_ms_start"]["p50"] > 0 and result["latency_ms_end"]["p95"] > 0


def test_soak_with_too_few_frames_exits_2_naming_the_option(tmp_path, capsys):
    assert lab_main(["soak", "--frames", "1", "--out-dir", str(tmp_path / "out")]) == 2
    error = capsys.readouterr().err
    assert "--frames must be an integer >= 2" in error and "Traceback" not in error


def test_core_soak_refuses_a_frame_count_that_is_not_an_integer():
    with pytest.raises(ValueError, match="--frames"):
        core_soak(True)

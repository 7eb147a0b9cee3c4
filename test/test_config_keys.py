# SPDX-License-Identifier: Apache-2.0
"""Renamed and removed tracker parameters are refused naming the new key; one range check names the field."""

import pytest

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.tracking.components import components_overrides
from cnn_fct_tracker.core.tracking.fct import FctConfig
from cnn_fct_tracker.core.tracking.pso import PsoConfig
from cnn_fct_tracker.core.tracking.tracker_config import RETIRED_KEYS, TrackerConfig
from cnn_fct_tracker.core.validation import check_range

REMOVED_CUES = ["iou_buffer", "height_iou", "observation_pass", "direction_weight", "reupdate_after_gap",
                "confidence_boost_iou", "gate_growth", "score_aware_age", "kalman.reference_frame_rate"]


@pytest.mark.parametrize("values, named", [
    ({"use_pso": True}, "use_pso was replaced by fct.search: pso"),
    ({"use_pso": False}, "use_pso was replaced by fct.search: pso"),
    ({"appearance_weight": 0.3}, "appearance_weight moved to fct.appearance_weight"),
    ({"max_coast_seconds": 0.2}, "max_coast_seconds moved to fct.max_coast_seconds"),
    ({"min_recovery_score": 0.1}, "min_recovery_score moved to fct.min_recovery_score"),
    ({"pso.num_particles": 30}, "pso.num_particles: the pso section moved to fct.pso"),
])
def test_a_renamed_key_is_refused_naming_the_new_one(values, named):
    with pytest.raises(ValueError) as error:
        config_io.build(TrackerConfig, values)
    assert named in str(error.value)


@pytest.mark.parametrize("key", REMOVED_CUES)
def test_a_removed_cue_is_refused_naming_where_it_was_judged(key):
    with pytest.raises(ValueError) as error:
        config_io.build(TrackerConfig, {key: 1})
    assert f"{key} was removed" in str(error.value) and "docs/tuning_report.md" in str(error.value)
    assert key not in config_io.flatten(TrackerConfig())


def test_the_new_keys_build_and_a_typo_still_gets_its_close_matches():
    config = config_io.build(TrackerConfig, {"use_fct": "true", "fct.search": "pso", "fct.pso.num_particles": "12",
                                             "fct.max_coast_seconds": 0.4, "fct.appearance_weight": 0.3})
    assert config.fct == FctConfig(search="pso", pso=PsoConfig(num_particles=12), max_coast_seconds=0.4,
                                   appearance_weight=0.3)
    with pytest.raises(ValueError, match="TrackerConfig.fct.search must be one of grid, pso, got 'swarm'"):
        config_io.build(TrackerConfig, {"fct.search": "swarm"})
    with pytest.raises(ValueError, match="TrackerConfig.fct.pso.num_particles must be an integer in"):
        config_io.build(TrackerConfig, {"fct.pso.num_particles": 1})
    with pytest.raises(ValueError, match="did you mean fct.search"):
        config_io.build(TrackerConfig, {"fct.serch": "pso"})
    assert set(RETIRED_KEYS).isdisjoint(config_io.flatten(TrackerConfig()))


def test_components_map_pso_to_the_fct_search():
    assert components_overrides("kalman,fct,pso") == ["use_fct=True", "use_cnn=False", "use_memory=False",
                                                      "use_cmc=False", "fct.search=pso"]
    assert "fct.search=grid" in components_overrides("kalman,fct")
    config = config_io.build(TrackerConfig, dict(o.split("=") for o in components_overrides("fct,pso,memory")))
    assert config.use_fct and config.use_memory and config.fct.search == "pso"
    with pytest.raises(ValueError, match="pso needs fct"):
        components_overrides("kalman,pso")


@pytest.mark.parametrize("kwargs, message", [
    (dict(low=0.0, high=1.0), "Owner.field must be in [0, 1], got 2.0"),
    (dict(low=0.0, high=1.0, low_open=True, high_open=True), "Owner.field must be in (0, 1), got 2.0"),
    (dict(high=1.5), "Owner.field must be <= 1.5, got 2.0"),
    (dict(low=3, low_open=True), "Owner.field must be > 3, got 2.0"),
    (dict(low=0.0, high=1.0, kind="a fraction"), "Owner.field must be a fraction in [0, 1], got 2.0"),
    (dict(low=0.0, high=1.0, unit=" seconds"), "Owner.field must be in [0, 1] seconds, got 2.0"),
    (dict(low=2.5, low_name="other", low_open=True), "Owner.field must be > other, got 2.0"),
])
def test_the_range_check_names_the_field_and_its_bounds(kwargs, message):
    with pytest.raises(ValueError) as error:
        check_range("Owner", "field", 2.0, **kwargs)
    assert str(error.value) == message


def test_the_range_check_refuses_what_is_not_a_number_and_takes_what_is_inside():
    for value in (float("nan"), float("inf"), True, "1", None):
        with pytest.raises(ValueError, match=r"Owner\.field must be a finite number"):
            check_range("Owner", "field", value, low=0.0)
    with pytest.raises(ValueError, match=r"Owner\.field must be an integer in \[1, 10\], got 2.5"):
        check_range("Owner", "field", 2.5, low=1, high=10, integer=True)
    check_range("Owner", "field", 3.0, low=1, high=10, integer=True)
    check_range("Owner", "field", float("inf"), low=0.0, low_open=True, allow_inf=True)
    with pytest.raises(ValueError, match="must be a number > 0"):
        check_range("Owner", "field", float("nan"), low=0.0, low_open=True, allow_inf=True)
    check_range("Owner", "field", 0.0, low=0.0, high=1.0)
    check_range("Owner", "field", 1.0, low=0.0, high=1.0)


def test_an_old_params_file_is_refused_by_the_cli_naming_the_new_key(tmp_path, capsys):
    from cnn_fct_tracker.cli import main

    old = tmp_path / "old.yaml"
    old.write_text("tracker_node:\n  ros__parameters:\n    use_fct: true\n    use_pso: true\n")
    with pytest.raises(ValueError, match=r"old\.yaml \[tracker_node\]: use_pso was replaced by fct.search: pso"):
        config_io.params_file_values(old, TrackerConfig, "tracker_node")
    from cnn_fct_tracker import SynthConfig, generate

    sequence = generate(SynthConfig(num_frames=3, num_walkers=1), tmp_path / "data")
    assert main(["track", str(sequence), "--out", str(tmp_path / "r.txt"), "--config", str(old)]) == 2
    error = capsys.readouterr().err
    assert "use_pso was replaced by fct.search: pso" in error and "Traceback" not in error
    assert not (tmp_path / "r.txt").exists()

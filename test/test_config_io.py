import pytest

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.tracker import TrackerConfig
from test.conftest import REPO


def test_flatten_build_round_trip():
    config = TrackerConfig(max_age=40)
    flat = config_io.flatten(config)
    assert flat["max_age"] == 40 and flat["kalman.position_std"] == 0.05
    assert config_io.build(TrackerConfig, flat) == config


def test_build_converts_strings_and_rejects_unknown_keys():
    config = config_io.build(TrackerConfig, {"max_age": "12", "fuse_score": "false", "kalman.aspect_std": "0.2"})
    assert config.max_age == 12 and config.fuse_score is False and config.kalman.aspect_std == 0.2
    with pytest.raises(ValueError, match="max_agee"):
        config_io.build(TrackerConfig, {"max_agee": 3})
    with pytest.raises(ValueError, match="not a boolean"):
        config_io.build(TrackerConfig, {"fuse_score": "maybe"})


def test_default_yaml_matches_the_dataclass_defaults():
    values = config_io.load_yaml_parameters(REPO / "config" / "tracker.yaml", "tracker_node")
    assert config_io.build(TrackerConfig, values) == TrackerConfig()
    assert set(values) == set(config_io.flatten(TrackerConfig()))


def test_every_field_is_documented():
    docs = config_io.field_docs(TrackerConfig)
    missing = [name for name in config_io.flatten(TrackerConfig()) if "." not in name and not docs.get(name)]
    assert missing == []

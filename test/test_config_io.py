# SPDX-License-Identifier: Apache-2.0
import pytest

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.detectors import DetectorConfig
from cnn_fct_tracker.core.segmentation import SegmentationConfig
from cnn_fct_tracker.core.tracker import TrackerConfig
from test.conftest import REPO


def test_flatten_build_round_trip():
    config = TrackerConfig(max_age_seconds=4.0)
    flat = config_io.flatten(config)
    assert flat["max_age_seconds"] == 4.0 and flat["kalman.position_std"] == 0.05
    assert config_io.build(TrackerConfig, flat) == config


def test_build_converts_strings_and_rejects_unknown_keys():
    config = config_io.build(TrackerConfig, {"min_hits": "12", "fuse_score": "false", "kalman.aspect_std": "0.2"})
    assert config.min_hits == 12 and config.fuse_score is False and config.kalman.aspect_std == 0.2
    with pytest.raises(ValueError, match="max_agee"):
        config_io.build(TrackerConfig, {"max_agee": 3})
    with pytest.raises(ValueError, match="not a boolean"):
        config_io.build(TrackerConfig, {"fuse_score": "maybe"})


STAGES = [("tracker_node", TrackerConfig), ("segmentation_node", SegmentationConfig),
          ("detection_node", DetectorConfig)]


@pytest.mark.parametrize("node, config_type", STAGES)
def test_default_yaml_matches_the_dataclass_defaults(node, config_type):
    values = config_io.load_yaml_parameters(REPO / "config" / "pipeline.yaml", node)
    assert config_io.build(config_type, values) == config_type()
    assert set(values) == set(config_io.flatten(config_type()))


@pytest.mark.parametrize("node, config_type", STAGES)
def test_every_field_is_documented(node, config_type):
    docs = config_io.flat_field_docs(config_type)
    missing = [name for name in config_io.flatten(config_type()) if not docs.get(name)]
    assert missing == []


def test_params_file_is_the_generated_one():
    from cnn_fct_tracker.cli import default_params_text

    assert (REPO / "config" / "pipeline.yaml").read_text() == default_params_text(), \
        "regenerate with: cnn-fct params --out config/pipeline.yaml"


@pytest.mark.parametrize("values, named", [
    ({"max_age_seconds": [3]}, "TrackerConfig.max_age_seconds: expected a number"),
    ({"max_age_seconds": None}, "TrackerConfig.max_age_seconds: expected a number"),
    ({"max_age": 60}, "'max_age' (did you mean max_age_seconds"),  # a params file from before times were seconds
    ({"gate_threshold": float("inf")}, "TrackerConfig.gate_threshold: inf is not a finite number"),
    ({"kalman.aspect_std": float("nan")}, "TrackerConfig.kalman.aspect_std: NaN"),
    ({"fct.num_featurs": 8}, "'fct.num_featurs' (did you mean fct.num_features"),
    ({"fct.num_features": 10 ** 8}, "TrackerConfig.fct.num_features must be <= 4096"),
    ({"embedding.model_path": 3}, "TrackerConfig.embedding.model_path: expected a string"),
])
def test_build_names_the_key_of_a_wrong_value_or_an_unknown_nested_key(values, named):
    with pytest.raises(ValueError) as error:
        config_io.build(TrackerConfig, values)
    assert named in str(error.value)


def test_build_keeps_an_infinite_default_and_integral_floats():
    config = config_io.build(TrackerConfig, {"embedding.gate_threshold": float("inf"), "min_hits": 12.0})
    assert config.embedding.gate_threshold == float("inf") and config.min_hits == 12 and type(config.min_hits) is int

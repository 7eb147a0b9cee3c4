# SPDX-License-Identifier: Apache-2.0
import pytest

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.detection.detectors import DetectorConfig
from cnn_fct_tracker.core.detection.segmentation import SegmentationConfig
from cnn_fct_tracker.core.tracking.tracker import TrackerConfig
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
    from cnn_fct_tracker.cli.verbs.params import default_params_text, method_params_text

    assert (REPO / "config" / "pipeline.yaml").read_text() == default_params_text(), \
        "regenerate with: cnn-fct params --out config/pipeline.yaml"
    assert (REPO / "config" / "method.yaml").read_text() == method_params_text(), \
        "regenerate with: cnn-fct params --method --out config/method.yaml"


def test_the_method_file_is_the_papers_pipeline_on_the_store_at_camera_rate():
    """What ros2 launch runs by default: the store's CNN + SVM, every tracker component, OSNet at 192 x 96."""
    method = REPO / "config" / "method.yaml"
    detector = config_io.build(DetectorConfig, config_io.load_yaml_parameters(method, "detection_node"))
    assert (detector.backend, detector.model_path, detector.threads) == ("cnn_svm_pretrained", "cnn_svm_pretrained", 1)
    tracker = config_io.build(TrackerConfig, config_io.load_yaml_parameters(method, "tracker_node"))
    assert tracker.use_fct and tracker.use_memory and tracker.use_cnn and tracker.fct.search == "pso"
    assert not tracker.use_cmc  # a static camera is the default; cmc is for moving ones
    embedding = tracker.embedding
    assert (embedding.backend, embedding.model_path) == ("onnx", "osnet_x0_25_msmt17")
    assert (embedding.input_height, embedding.input_width, embedding.threads, embedding.parallel_sessions) == \
        (192, 96, 1, 0)
    # Everything else is the skeleton's: only the listed fields differ.
    skeleton, flat = config_io.flatten(TrackerConfig()), config_io.flatten(tracker)
    assert {k for k in flat if flat[k] != skeleton[k]} == {
        "use_fct", "use_memory", "use_cnn", "fct.search", "embedding.model_path", "embedding.input_height",
        "embedding.input_width", "embedding.threads", "embedding.parallel_sessions"}


@pytest.mark.parametrize("values, named", [
    ({"max_age_seconds": [3]}, "TrackerConfig.max_age_seconds: expected a number"),
    ({"max_age_seconds": None}, "TrackerConfig.max_age_seconds: expected a number"),
    ({"max_age": 60}, "'max_age' (did you mean max_age_seconds"),  # a params file from before times were seconds
    ({"max_age_seconds": float("inf")}, "TrackerConfig.max_age_seconds: inf is not a finite number"),
    ({"kalman.position_std": "inf"}, "TrackerConfig.kalman.position_std: 'inf' is not a finite number"),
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


@pytest.mark.parametrize("value", [float("inf"), "inf", "Infinity"])
def test_the_gate_takes_an_infinity_as_its_docstring_says_no_gate(value):
    """gate_threshold's default is finite, but its field allows inf (``--set gate_threshold=inf``, YAML ``.inf``)."""
    assert config_io.build(TrackerConfig, {"gate_threshold": value}).gate_threshold == float("inf")


TWO_CAMERAS = """\
/**:
  ros__parameters:
    min_hits: 4
/**/tracker_node:
  ros__parameters:
    max_age_seconds: 2.0
    kalman: {position_std: 0.07}
tracker_node:
  ros__parameters:
    min_hits: 5
/cam0/tracker_node:
  ros__parameters:
    max_age_seconds: 3.1
/*/tracker_node:
  ros__parameters:
    kalman: {aspect_std: 0.3}
/cam1/tracker_node:
  ros__parameters:
    max_age_seconds: 1.7
/**/detection_node:
  ros__parameters:
    max_detections: 9
"""


@pytest.mark.parametrize("name, namespace, expected", [
    # Every section that applies, in file order, key by key, as rcl applies them (checked against rclpy
    # with the same file in test_namespaces.py for cam0 and cam1).
    ("tracker_node", "", {"min_hits": 5, "max_age_seconds": 2.0, "kalman.position_std": 0.07}),
    ("tracker_node", "cam0", {"min_hits": 4, "max_age_seconds": 3.1, "kalman.position_std": 0.07,
                              "kalman.aspect_std": 0.3}),
    ("/cam1/tracker_node", "", {"min_hits": 4, "max_age_seconds": 1.7, "kalman.position_std": 0.07,
                                "kalman.aspect_std": 0.3}),
    ("tracker_node", "/robot/cam0", {"min_hits": 4, "max_age_seconds": 2.0, "kalman.position_std": 0.07}),
    ("detection_node", "cam0", {"min_hits": 4, "max_detections": 9}),
])
def test_load_yaml_parameters_applies_plain_wildcard_and_namespaced_sections_in_file_order(
        tmp_path, name, namespace, expected):
    path = tmp_path / "two_cameras.yaml"
    path.write_text(TWO_CAMERAS)
    assert config_io.load_yaml_parameters(path, name, namespace) == expected


@pytest.mark.parametrize("key, node, applies", [
    ("tracker_node", "/tracker_node", True), ("tracker_node", "/cam0/tracker_node", False),
    ("cam0/tracker_node", "/cam0/tracker_node", True), ("/**/tracker_node", "/tracker_node", True),
    ("/**/tracker_node", "/a/b/tracker_node", True), ("/**/tracker_node", "/cam0/detection_node", False),
    ("/*/tracker_node", "/tracker_node", False), ("/*/tracker_node", "/cam0/tracker_node", True),
    ("/*", "/cam0/tracker_node", False), ("/**", "/cam0/tracker_node", True),
    ("/**/cam0/*", "/robot/cam0/tracker_node", True), ("/cam0/tracker_node", "/cam1/tracker_node", False),
])
def test_node_keys_match_fully_qualified_names_as_rcl_does(key, node, applies):
    assert config_io.node_key_matches(key, node) is applies


def test_the_default_params_file_applies_in_any_namespace():
    for namespace in ("", "cam0", "/robot/cam1"):
        values = config_io.load_yaml_parameters(REPO / "config" / "pipeline.yaml", "tracker_node", namespace)
        assert config_io.build(TrackerConfig, values) == TrackerConfig()


@pytest.mark.parametrize("text, named", [
    ("/cam-0/tracker_node:\n  ros__parameters: {min_hits: 3}\n", "'/cam-0/tracker_node' is not a node name"),
    ("tracker_node:\n  ros__parameters: 3\n", "section 'tracker_node' must be `ros__parameters:`"),
    ("- tracker_node\n", "expected node sections"),
])
def test_a_malformed_params_file_is_refused_naming_the_file_and_the_section(tmp_path, text, named):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(ValueError) as error:
        config_io.load_yaml_parameters(path, "tracker_node")
    assert named in str(error.value) and str(path) in str(error.value)


def test_a_params_file_that_is_missing_or_a_folder_is_named_as_such(tmp_path):
    with pytest.raises(FileNotFoundError, match=f"parameters file not found: {tmp_path / 'none.yaml'}"):
        config_io.load_yaml_parameters(tmp_path / "none.yaml", "tracker_node")
    with pytest.raises(FileNotFoundError, match=f"parameters file {tmp_path} is a folder, not a file"):
        config_io.load_yaml_parameters(tmp_path, "tracker_node")


@pytest.mark.parametrize("text, node, namespace", [
    ("tracker_node:\n  ros__parameters: {min_hits: 3}\n", "tracker_node", "cam0"),  # what rcl drops silently
    ("/cam0/tracker_node:\n  ros__parameters: {min_hits: 3}\n/cam1/tracker_node:\n  ros__parameters: {min_hits: 4}\n",
     "tracker_node", ""),  # the offline command line (root namespace) given a file for namespaced nodes only
])
def test_sections_that_name_the_node_but_do_not_apply_are_an_error_not_defaults(tmp_path, text, node, namespace):
    path = tmp_path / "cams.yaml"
    path.write_text(text)
    with pytest.raises(ValueError, match="no section applies to /.*tracker_node.*'/\\*\\*/tracker_node'"):
        config_io.load_yaml_parameters(path, node, namespace)
    assert config_io.load_yaml_parameters(path, "detection_node", namespace) == {}  # nothing meant for it: none


def test_sections_for_other_namespaces_are_fine_when_one_applies(tmp_path):
    path = tmp_path / "cams.yaml"
    path.write_text("/cam0/tracker_node:\n  ros__parameters: {min_hits: 3}\n"
                    "/cam1/tracker_node:\n  ros__parameters: {min_hits: 4}\n")
    assert config_io.load_yaml_parameters(path, "tracker_node", "cam1") == {"min_hits": 4}
    assert config_io.sections_missing_the_node(config_io.read_params_document(path), "/cam0/tracker_node") == []
    assert config_io.sections_missing_the_node(config_io.read_params_document(path), "/cam2/tracker_node") == \
        ["/cam0/tracker_node", "/cam1/tracker_node"]


@pytest.mark.parametrize("module, named", [
    ("detection_node", ["'cnn_svm_pretrained' is not in the store", "make models"]),
    ("tracker_node", ["'osnet_x0_25_msmt17' is not installed", "cnn-fct models install --from DIR|URL"]),
])
def test_the_method_without_the_store_stops_a_node_naming_the_command_that_installs_it(module, named, tmp_path):
    """What a robot without `make models` gets from ros2 launch: exit 2, the install command, no traceback."""
    pytest.importorskip("rclpy")
    pytest.importorskip("vision_msgs.msg")
    import subprocess
    import sys

    from test.conftest import private_domain_environment

    env = {**private_domain_environment(), "CNN_FCT_MODELS": str(tmp_path / "empty-store")}
    completed = subprocess.run(
        [sys.executable, "-m", f"cnn_fct_tracker.nodes.{module}", "--ros-args", "--params-file",
         str(REPO / "config" / "method.yaml"), "-p", "exit_on_configure_failure:=true"],
        env=env, capture_output=True, text=True, timeout=60)
    output = completed.stdout + completed.stderr
    assert completed.returncode == 2, output
    assert all(text in output for text in named), output
    assert "Traceback" not in output

# SPDX-License-Identifier: Apache-2.0
"""The nodes in-process, exchanging real messages over Fast DDS (loopback, own domain)."""


import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import Header  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from vision_msgs.msg import Detection2DArray  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.core.detections import Detections  # noqa: E402
from cnn_fct_tracker.nodes.detection_node import DetectionNode  # noqa: E402
from cnn_fct_tracker.nodes.segmentation_node import SegmentationNode  # noqa: E402
from cnn_fct_tracker.nodes.tracker_node import TrackerNode  # noqa: E402

RELIABLE = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


def header(frame, fps=25.0):
    return Header(stamp=conv.ns_to_stamp(1_000_000_000 + int(frame * 1e9 / fps)), frame_id="cam")


def detections_only_tracker(ros, *parameters):
    """Start a tracker node on detections alone (min_hits 1, plus ``parameters``): client, publisher, tracks."""
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[  # a replay: every frame answered
        Parameter("use_image", value=False), Parameter("min_hits", value=1), Parameter("drop_when_busy", value=False),
        *parameters]))
    client = ros.node("client")
    received = []
    client.create_subscription(Detection2DArray, "/tracker_node/tracks", received.append, RELIABLE)
    publisher = client.create_publisher(Detection2DArray, "detections", RELIABLE)
    ros.wait_connected(publisher)
    ros.wait_connected(tracker.tracks_pub)
    return tracker, client, publisher, received


def paired_tracker(ros, *parameters):
    """Start a tracker node on images and detections (reliable images, ``parameters`` added).

    A client publishes both and collects tracks; returns the node, both publishers and the received list.
    """
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[  # a replay: every frame answered
        Parameter("image_reliability", value="reliable"), Parameter("drop_when_busy", value=False), *parameters]))
    client = ros.node("client")
    received = []
    client.create_subscription(Detection2DArray, "/tracker_node/tracks", received.append, RELIABLE)
    images = client.create_publisher(Image, "image", RELIABLE)
    detections = client.create_publisher(Detection2DArray, "detections", RELIABLE)
    for publisher in (images, detections, tracker.tracks_pub):
        ros.wait_connected(publisher)
    return tracker, images, detections, received


def test_tracker_node_one_output_per_input_and_stable_ids(ros):
    tracker, client, publisher, received = detections_only_tracker(ros)
    for frame in range(10):
        boxes = np.array([[10.0 + 3 * frame, 10.0, 20.0, 40.0], [200.0 - 3 * frame, 10.0, 20.0, 40.0]])
        if frame == 5:
            boxes = boxes[:0]  # an empty frame still gets its (empty) tracks message
        publisher.publish(conv.detections_to_msg(Detections.from_tlwh(boxes, np.full(len(boxes), 0.9)), header(frame)))
    assert ros.spin_until(lambda: len(received) == 10)
    assert [len(m.detections) for m in received] == [2, 2, 2, 2, 2, 0, 2, 2, 2, 2]
    assert {d.id for m in received for d in m.detections} == {"1", "2"}
    assert received[3].header.stamp == header(3).stamp


def test_tracker_node_pairs_images_by_stamp_and_publishes_debug_image(ros):
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[  # a replay: every frame answered
        Parameter("image_reliability", value="reliable"), Parameter("image_depth", value=10),
        Parameter("drop_when_busy", value=False)]))
    client = ros.node("client")
    debug = []
    client.create_subscription(Image, "/tracker_node/debug_image", debug.append, RELIABLE)
    images = client.create_publisher(Image, "image", RELIABLE)
    detections = client.create_publisher(Detection2DArray, "detections", RELIABLE)
    ros.wait_connected(images)
    ros.wait_connected(detections)
    assert ros.spin_until(lambda: tracker.outputs.debug.get_subscription_count() >= 1)
    frame = np.zeros((48, 64, 3), np.uint8)
    for k in range(3):
        detections.publish(conv.detections_to_msg(Detections.from_tlwh([[5, 5, 10, 20]], [0.9]), header(k)))
        images.publish(conv.numpy_to_image(frame, "bgr8", header(k)))
    assert ros.spin_until(lambda: len(debug) == 3)
    assert tracker.counters["unpaired_detections"] == 0
    assert conv.image_to_bgr(debug[0]).shape == (48, 64, 3)
    assert debug[0].header.stamp == header(0).stamp


def test_tracker_parameters_refuse_invalid_values_and_keep_the_old_one(ros):
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[Parameter("use_image", value=False)]))
    result = tracker.set_parameters([Parameter("min_hits", value=0)])[0]
    assert not result.successful and "min_hits" in result.reason
    assert tracker.get_parameter("min_hits").value == 2 and tracker.tracker.config.min_hits == 2
    assert tracker.set_parameters([Parameter("max_age_seconds", value=3.0)])[0].successful
    assert tracker.tracker.config.max_age_seconds == 3.0
    described = tracker.describe_parameter("high_score_threshold")
    assert "first matching stage" in described.description


def test_tracker_refuses_the_cnn_component_without_a_loadable_model(ros, tmp_path):
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[Parameter("use_image", value=False)]))
    result = tracker.set_parameters([Parameter("use_cnn", value=True)])[0]
    assert not result.successful and "model_path" in result.reason
    junk = tmp_path / "reid.onnx"
    junk.write_bytes(b"not a network")
    result = tracker.set_parameters_atomically([Parameter("use_cnn", value=True),
                                                Parameter("embedding.model_path", value=str(junk))])
    assert not result.successful and "reid.onnx" in result.reason
    assert tracker.get_parameter("use_cnn").value is False and not tracker.tracker.config.use_cnn


def test_tracker_node_runs_the_cnn_component_on_paired_images(ros, shared_dir):
    model = shared_dir / "models" / "osnet_x0_25_msmt17.onnx"
    if not model.is_file():
        pytest.skip(f"{model} not found")
    tracker, images, detections, received = paired_tracker(
        ros, Parameter("image_depth", value=10), Parameter("min_hits", value=1), Parameter("use_cnn", value=True),
        Parameter("embedding.model_path", value=str(model)))
    for k in range(4):
        frame = np.full((120, 160, 3), 90, np.uint8)
        frame[20:100, 30 + 2 * k:60 + 2 * k] = (40, 40, 220)
        images.publish(conv.numpy_to_image(frame, "bgr8", header(k)))
        detections.publish(conv.detections_to_msg(Detections.from_tlwh([[30.0 + 2 * k, 20, 30, 80]], [0.9]),
                                                  header(k)))
    assert ros.spin_until(lambda: len(received) == 4)
    assert {d.id for m in received for d in m.detections} == {"1"}
    table = tracker.tracker.table
    assert table.has_embedding[0] and table.embedding[0].shape == (512,)


def test_backward_jump_and_reset_service_reset_the_tracker(ros):
    tracker, client, publisher, received = detections_only_tracker(ros)
    one = conv.detections_to_msg(Detections.from_tlwh([[5, 5, 10, 20]], [0.9]), header(0))
    for frame in (50, 51, 0):  # a looping bag jumps back 2 s
        one.header = header(frame)
        publisher.publish(one)
    assert ros.spin_until(lambda: len(received) == 3)
    assert tracker.counters["backward_jumps"] == 1 and tracker.counters["resets"] == 1
    assert received[2].detections[0].id == "2"  # a new ID: the old one is never handed to someone else
    reset = ros.ready_client(client, Trigger, "/tracker_node/reset")
    future = reset.call_async(Trigger.Request())
    assert ros.spin_until(future.done) and future.result().success
    assert tracker.counters["resets"] == 2 and tracker.tracker.track_count == 0


def test_segmentation_node_publishes_mask_and_regions_with_the_source_header(ros):
    node = ros.add(SegmentationNode(context=ros.context, parameter_overrides=[
        Parameter("image_reliability", value="reliable"), Parameter("image_depth", value=20),
        Parameter("warmup_frames", value=1)]))
    client = ros.node("client")
    masks, regions = [], []
    client.create_subscription(Image, "/segmentation_node/mask", masks.append, RELIABLE)
    client.create_subscription(Detection2DArray, "/segmentation_node/regions", regions.append, RELIABLE)
    images = client.create_publisher(Image, "image", RELIABLE)
    ros.wait_connected(images)
    ros.wait_connected(node.mask_pub)
    ros.wait_connected(node.regions_pub)
    for k in range(4):
        frame = np.full((120, 160, 3), 90, np.uint8)
        if k >= 2:
            frame[30:90, 60:85] = 250  # a person-shaped bright blob appears
        images.publish(conv.numpy_to_image(frame, "bgr8", header(k)))
    bad = conv.numpy_to_image(frame, "bgr8", header(4))
    bad.step = 3  # undecodable: still answered, with empty outputs
    images.publish(bad)
    assert ros.spin_until(lambda: len(masks) == 5 and len(regions) == 5)
    assert masks[2].encoding == "mono8" and masks[2].header.stamp == header(2).stamp
    assert len(regions[1].detections) == 0 and len(regions[2].detections) == 1
    bbox = regions[2].detections[0].bbox
    assert abs(bbox.size_x - 25) <= 3 and abs(bbox.size_y - 60) <= 3
    assert len(regions[4].detections) == 0


def test_detection_node_with_a_missing_model_fails_configure_cleanly(ros, tmp_path):
    node = ros.add(DetectionNode(context=ros.context, parameter_overrides=[
        Parameter("backend", value="onnx"), Parameter("model_path", value=str(tmp_path / "missing.onnx"))]))
    assert node.detector is None and node.subscription is None
    (tmp_path / "bad.onnx").write_bytes(b"not a model")
    node.set_parameters([Parameter("model_path", value=str(tmp_path / "bad.onnx"))])
    from rclpy.lifecycle import TransitionCallbackReturn
    assert node.trigger_configure() == TransitionCallbackReturn.FAILURE


def test_detection_node_regions_backend_and_label_info(ros):
    node = ros.add(DetectionNode(context=ros.context))
    client = ros.node("client")
    received, labels = [], []
    from rclpy.qos import DurabilityPolicy
    from vision_msgs.msg import LabelInfo
    client.create_subscription(Detection2DArray, "/detection_node/detections", received.append, RELIABLE)
    client.create_subscription(LabelInfo, "/detection_node/label_info", labels.append,
                               QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                                          durability=DurabilityPolicy.TRANSIENT_LOCAL))
    regions = client.create_publisher(Detection2DArray, "regions", RELIABLE)
    ros.wait_connected(regions)
    ros.wait_connected(node.detections_pub)
    blob = conv.detections_to_msg(Detections.from_tlwh([[10, 10, 20, 50]], [0.6]), header(0), {0: "foreground"})
    regions.publish(blob)
    regions.publish(Detection2DArray(header=header(1)))
    assert ros.spin_until(lambda: len(received) == 2 and len(labels) == 1)
    hypothesis = received[0].detections[0].results[0].hypothesis
    assert hypothesis.class_id == "person" and 0.0 <= hypothesis.score <= 1.0
    assert len(received[1].detections) == 0
    assert labels[0].class_map[0].class_name == "person"


def test_incompatible_qos_is_reported_with_the_topic(ros):
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[Parameter("use_image", value=False)]))
    client = ros.node("client")
    best_effort = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
    client.create_publisher(Detection2DArray, "detections", best_effort)  # the node subscribes reliably
    assert ros.spin_until(lambda: tracker.counters["incompatible_qos"] >= 1)


def test_detection_node_public_backend_relays_recorded_detections(ros):
    node = ros.add(DetectionNode(context=ros.context, parameter_overrides=[Parameter("backend", value="public")]))
    client = ros.node("client")
    received = []
    client.create_subscription(Detection2DArray, "/detection_node/detections", received.append, RELIABLE)
    recorded = client.create_publisher(Detection2DArray, "detections_in", RELIABLE)
    ros.wait_connected(recorded)
    ros.wait_connected(node.detections_pub)
    boxes = np.array([[10.0, 10.0, 20.0, 50.0], [np.nan, 0.0, 5.0, 5.0], [40.0, 10.0, 20.0, 50.0]])
    recorded.publish(conv.detections_to_msg(Detections.from_tlwh(boxes, np.array([0.9, 0.9, 0.05])), header(0)))
    assert ros.spin_until(lambda: len(received) == 1)
    # the NaN box is dropped, the one under score_threshold (0.1) too
    assert len(received[0].detections) == 1 and received[0].header.stamp == header(0).stamp


def test_frame_links_take_qos_overrides(ros):
    from rclpy.qos import DurabilityPolicy

    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[
        Parameter("use_image", value=False),
        Parameter("qos_overrides./tracker_node/tracks.publisher.durability", value="transient_local"),
        Parameter("qos_overrides./tracker_node/tracks.publisher.depth", value=50)]))
    assert tracker.tracks_pub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert tracker.tracks_pub.qos_profile.depth == 50


def test_tracker_node_with_a_model_that_does_not_load_stays_unconfigured_and_says_why(ros, tmp_path, capfd):
    missing = tmp_path / "missing_reid.onnx"
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[
        Parameter("use_image", value=False), Parameter("use_cnn", value=True),
        Parameter("embedding.model_path", value=str(missing))]))
    assert tracker.tracker is None and not tracker.tracks_pub.is_activated
    failure = [line for line in capfd.readouterr().err.splitlines() if "configure failed" in line]
    assert len(failure) == 1 and str(missing) in failure[0], failure
    # Unconfigured, a parameter change is only validated; the next configure loads the model it names.
    assert tracker.set_parameters([Parameter("use_cnn", value=False)])[0].successful
    from rclpy.lifecycle import TransitionCallbackReturn
    assert tracker.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert tracker.trigger_activate() == TransitionCallbackReturn.SUCCESS
    assert tracker.tracker is not None and tracker.tracks_pub.is_activated


def test_tracker_node_lifecycle_cycle_and_reset_while_unconfigured(ros):
    from rclpy.lifecycle import TransitionCallbackReturn

    tracker, client, publisher, received = detections_only_tracker(ros)
    reset = ros.ready_client(client, Trigger, "/tracker_node/reset")  # the service lives as long as the node
    one = conv.detections_to_msg(Detections.from_tlwh([[5, 5, 10, 20]], [0.9]), header(0))
    publisher.publish(one)
    assert ros.spin_until(lambda: len(received) == 1)
    assert tracker.trigger_deactivate() == TransitionCallbackReturn.SUCCESS
    # Inactive: not subscribed (the one lifecycle of both nodes), so what is published is neither heard nor answered.
    assert tracker.inputs == [] and ros.spin_until(lambda: publisher.get_subscription_count() == 0)
    one.header = header(1)
    publisher.publish(one)
    ros.spin_until(lambda: False, timeout=0.3)
    assert tracker.counters["detections_in"] == 1 and len(received) == 1
    assert tracker.trigger_cleanup() == TransitionCallbackReturn.SUCCESS and tracker.tracker is None
    assert ros.spin_until(reset.service_is_ready)  # cleanup leaves the service as it was
    future = reset.call_async(Trigger.Request())
    assert ros.spin_until(future.done) and not future.result().success
    assert "not configured" in future.result().message
    # configure again (the QoS-override parameters are not declared twice), and it answers again
    assert tracker.trigger_configure() == TransitionCallbackReturn.SUCCESS
    assert tracker.trigger_activate() == TransitionCallbackReturn.SUCCESS
    ros.wait_connected(publisher)  # subscribed again on activate
    one.header = header(2)
    publisher.publish(one)
    assert ros.spin_until(lambda: len(received) == 2)
    # IDs count on over cleanup and configure: one ID is one person for the node's whole life
    assert tracker.counters["tracks_out"] == 2 and received[1].detections[0].id == "2"


def test_unwritable_report_path_is_logged_once_and_the_node_keeps_running(ros, tmp_path, capfd):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the report's folder should be")
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[
        Parameter("use_image", value=False), Parameter("report_path", value=str(blocker / "report.json"))]))
    client = ros.node("client")
    received = []
    client.create_subscription(Detection2DArray, "/tracker_node/tracks", received.append, RELIABLE)
    publisher = client.create_publisher(Detection2DArray, "detections", RELIABLE)
    ros.wait_connected(publisher)
    for frame in range(3):
        publisher.publish(conv.detections_to_msg(Detections.from_tlwh([[5, 5, 10, 20]], [0.9]), header(frame)))
        assert ros.spin_until(lambda: len(received) == frame + 1)
        tracker._publish_diagnostics()  # what the timer does: must not raise
    tracker.destroy_node()  # writes at exit too: must not raise either
    err = capfd.readouterr().err
    assert err.count("cannot write report_path") == 1 and "not_a_folder" in err
    assert tracker.report.failed


NODE_TYPES = {"tracker_node": "TrackerNode", "detection_node": "DetectionNode", "segmentation_node": "SegmentationNode",
              "bag_player": "BagPlayer", "track_recorder": "TrackRecorder"}


def config_names(node_name: str) -> set[str]:
    """Return the parameters of ``node_name``'s config dataclasses (prefixed as the node declares them)."""
    from cnn_fct_tracker.core import config_io
    from cnn_fct_tracker.core.detection.detectors import DetectorConfig
    from cnn_fct_tracker.core.detection.segmentation import SegmentationConfig
    from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

    configs = {"tracker_node": [("", TrackerConfig)], "segmentation_node": [("", SegmentationConfig)],
               "detection_node": [("", DetectorConfig), ("segmentation.", SegmentationConfig)]}
    return {prefix + name for prefix, config in configs.get(node_name, []) for name in config_io.flatten(config())}


@pytest.mark.parametrize("node_name", sorted(NODE_TYPES))
def test_node_parameters_name_exactly_what_each_node_declares(ros, tmp_path, node_name):
    # node_parameters is what the command line reads a params file's node section with (config_io.params_file_values):
    # config fields + node_only_names + the prefixed families must be exactly what the node declares, nothing else.
    import importlib

    from cnn_fct_tracker import node_parameters

    needed = {"bag_player": {"bag_path": str(bag_with_one_topic(tmp_path))},
              "track_recorder": {"output_path": str(tmp_path / "tracks.txt")}}.get(node_name, {})
    module = importlib.import_module(f"cnn_fct_tracker.nodes.{node_name}")
    node = ros.add(getattr(module, NODE_TYPES[node_name])(context=ros.context, parameter_overrides=[
        Parameter(k, value=v) for k, v in needed.items()]))
    declared = set(node._parameters)
    families = {name for name in declared if name.startswith(node_parameters.NODE_PREFIXES[node_name])}
    assert declared - families == config_names(node_name) | node_parameters.node_only_names(node_name)
    if node_name in ("tracker_node", "detection_node"):  # the command line reads their sections
        import yaml

        from cnn_fct_tracker.core import config_io
        from cnn_fct_tracker.core.detection.detectors import DetectorConfig
        from cnn_fct_tracker.core.tracking.tracker import TrackerConfig

        values = {name: parameter.value for name, parameter in node._parameters.items()}
        path = tmp_path / "all.yaml"
        path.write_text(yaml.safe_dump({f"/**/{node_name}": {"ros__parameters": values}}))
        config_type = TrackerConfig if node_name == "tracker_node" else DetectorConfig
        config_io.params_file_values(path, config_type, node_name)  # accepts every one (raises on an unknown key)


def bag_with_one_topic(tmp_path):
    """Write a small rosbag2 folder for bag_player to load; return its path."""
    pytest.importorskip("rosbags")
    from test import bag_tools

    return bag_tools.write_bag(tmp_path / "bag")


def test_track_recorder_skips_tracks_its_frame_numbering_cannot_place_and_says_so(ros, tmp_path, capfd):
    from cnn_fct_tracker.core.data.mot import load_results
    from cnn_fct_tracker.nodes.track_recorder import TrackRecorder

    out = tmp_path / "tracks.txt"
    recorder = ros.add(TrackRecorder(context=ros.context, parameter_overrides=[
        Parameter("output_path", value=str(out)), Parameter("frame_rate", value=25.0),
        Parameter("start_time", value=1.04)]))  # frame 1 is stamped 1.04 s: header(0), 1.00 s, is before it
    publisher = ros.node("client").create_publisher(Detection2DArray, "tracks", RELIABLE)
    ros.wait_connected(publisher)
    one = Detections.from_tlwh([[5, 5, 10, 20]], [0.9])
    for frame in (0, 1, 2, 2):  # frame 0 of the bag is before start_time; frame 2 comes twice
        message = conv.detections_to_msg(one, header(frame))
        message.detections[0].id = "1"
        publisher.publish(message)
    assert ros.spin_until(lambda: recorder.messages == 4)
    recorder.flush()
    assert recorder.counters == {"lost_messages": 0, "before_start": 1, "frame_collisions": 1}
    assert load_results(out)[0].tolist() == [1, 2]  # before: frame 0 written, and frame 2 replaced silently
    err = capfd.readouterr().err
    assert "before frame 1: start_time 1.04 / frame_rate 25 do not match the stamps; message skipped" in err

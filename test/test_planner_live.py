# SPDX-License-Identifier: Apache-2.0
"""A planner-side subscriber on the live graph: every TrackedObject field filled, or explicitly invalid.

bag_player -> segmentation -> detection -> tracker (ground plane on, camera_info from this test) as processes over
DDS on loopback; this process subscribes ``~/tracked_objects``, ``~/tracks``, ``~/detections_3d`` and ``~/markers``.
"""

import math
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")
pytest.importorskip("rosbags")
msgs = pytest.importorskip("cnn_fct_tracker_msgs.msg")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CameraInfo  # noqa: E402
from vision_msgs.msg import Detection2DArray, Detection3DArray  # noqa: E402
from visualization_msgs.msg import MarkerArray  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.bags import BagOptions, mot2bag  # noqa: E402
from cnn_fct_tracker.core.data.synth import SynthConfig, generate  # noqa: E402
from cnn_fct_tracker.graph import WAIT_FOR, Graph, GraphConfig, bag_frame_stamps  # noqa: E402
from test.conftest import REPO, private_domain_environment  # noqa: E402

pytestmark = pytest.mark.slow
TrackedObject = msgs.TrackedObject
FRAMES = 40


def check_object(obj, frame_index) -> None:
    """Every field of one object is usable: filled, or marked invalid with NaN."""
    where = f"frame {frame_index}, track {obj.id}"
    assert obj.id >= 1 and obj.state in (0, 1, 2, 3), where
    assert obj.class_id == "person" and 0.0 <= obj.score <= 1.0, where
    assert obj.age >= obj.time_since_update >= 0.0 and obj.hits >= 1, where
    assert (obj.time_since_update == 0.0) == (obj.state in (TrackedObject.STATE_CONFIRMED,
                                                            TrackedObject.STATE_TENTATIVE)), where
    assert obj.bbox.size_x > 0 and obj.bbox.size_y > 0, where
    values = [obj.bbox.center.position.x, obj.bbox.center.position.y, obj.velocity_x, obj.velocity_y,
              obj.velocity_height]
    assert all(math.isfinite(v) for v in values), where
    covariance = np.array(obj.image_covariance).reshape(4, 4)
    assert np.allclose(covariance, covariance.T) and np.linalg.eigvalsh(covariance).min() > 0, where
    ground = [obj.ground_position.x, obj.ground_position.y, obj.ground_position.z, obj.ground_velocity.x,
              obj.ground_velocity.y, obj.ground_velocity.z, *obj.ground_covariance]
    if obj.ground_valid:
        assert all(math.isfinite(v) for v in ground) and obj.ground_position.z == 0.0, where
        assert obj.ground_position.x > 0.0, where  # in front of the camera
        block = np.array(obj.ground_covariance).reshape(4, 4)[:2, :2]
        assert np.linalg.eigvalsh(block).min() > 0, where
    else:
        assert all(math.isnan(v) for v in ground), where


def test_planner_subscriber_gets_every_field_from_the_live_graph(tmp_path):
    root = generate(SynthConfig(name="PLANNER", num_frames=FRAMES, seed=5, scenarios=("person_occlusion",)), tmp_path)
    bag = mot2bag(root, tmp_path / "bag", BagOptions(start_time=1.0))
    stamps = bag_frame_stamps(bag, "/camera/image_raw")
    env = private_domain_environment()
    ground = {"ground.enabled": "true", "ground.height_m": "3.0", "ground.pitch_deg": "20.0",
              "ground.frame_id": "base_footprint", "use_cnn": "false"}
    wait_for = ",".join([*WAIT_FOR, "/tracker_node/tracked_objects=1", "/tracker_node/markers=1",
                         "/tracker_node/detections_3d=1"])
    config = GraphConfig(bag_path=bag, output_path=tmp_path / "live.txt", params_file=REPO / "config" / "pipeline.yaml",
                         frame_rate=25.0, start_time=1.0, log_dir=tmp_path / "logs",
                         node_parameters={"tracker_node": ground, "bag_player": {"wait_for": wait_for}})

    context = rclpy.context.Context()
    rclpy.init(context=context, domain_id=int(env["ROS_DOMAIN_ID"]))
    executor = SingleThreadedExecutor(context=context)
    planner = rclpy.create_node("planner", context=context)
    executor.add_node(planner)
    got = {"objects": [], "tracks": [], "markers": [], "3d": []}
    reliable = QoSProfile(depth=200, reliability=ReliabilityPolicy.RELIABLE)
    planner.create_subscription(msgs.TrackedObjectArray, "/tracker_node/tracked_objects", got["objects"].append,
                                reliable)
    planner.create_subscription(Detection2DArray, "/tracker_node/tracks", got["tracks"].append, reliable)
    planner.create_subscription(MarkerArray, "/tracker_node/markers", got["markers"].append, reliable)
    planner.create_subscription(Detection3DArray, "/tracker_node/detections_3d", got["3d"].append, reliable)
    # Beside /camera/image_raw, with the QoS of the images (the graph subscribes them reliable: so is camera_info).
    info = planner.create_publisher(CameraInfo, "/camera/camera_info", 10)
    camera = CameraInfo(width=640, height=480, distortion_model="plumb_bob", d=[0.0] * 5,
                        k=[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0])
    planner.create_timer(0.1, lambda: info.publish(camera))
    graph = Graph(config, env)
    try:
        graph.start()
        deadline = time.monotonic() + 180
        while time.monotonic() < deadline and not graph.failed() and (
                len(got["objects"]) < FRAMES or graph.processes["bag_player"].poll() is None):
            executor.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.05)
    finally:
        codes = graph.stop()
        executor.shutdown()
        planner.destroy_node()
        rclpy.shutdown(context=context)
    logs = {p.name: p.read_text()[-1500:] for p in (tmp_path / "logs").iterdir()}
    assert all(code == 0 for code in codes.values()), (codes, logs)

    assert len(got["objects"]) == len(got["tracks"]) == FRAMES, logs
    assert [conv.stamp_to_ns(m.header.stamp) for m in got["objects"]] == stamps
    assert len({m.session for m in got["objects"]}) == 1
    states, valid = set(), 0
    for index, (objects, tracks) in enumerate(zip(got["objects"], got["tracks"])):
        assert objects.header == tracks.header
        for obj in objects.objects:
            check_object(obj, index)
            states.add(obj.state)
            valid += obj.ground_valid
        # The reported ones are exactly ~/tracks' IDs of the same frame.
        reported = {o.id for o in objects.objects if o.state in (TrackedObject.STATE_CONFIRMED,
                                                                  TrackedObject.STATE_COASTING)}
        assert reported == {int(d.id) for d in tracks.detections}, index
        if valid:
            assert objects.ground_frame_id == "base_footprint"
    assert TrackedObject.STATE_CONFIRMED in states and valid > 0
    # The standard 3-D output: per frame with ground positions, the reported tracks among them, in the ground frame.
    objects_at = {conv.stamp_to_ns(m.header.stamp): m for m in got["objects"]}
    assert got["3d"] and all(a.header.frame_id == "base_footprint" for a in got["3d"])
    for array in got["3d"]:
        objects = objects_at[conv.stamp_to_ns(array.header.stamp)]
        placed = {str(o.id): o for o in objects.objects if o.ground_valid and o.state in (
            TrackedObject.STATE_CONFIRMED, TrackedObject.STATE_COASTING)}
        assert {d.id for d in array.detections} == set(placed)
        for detection in array.detections:
            position = detection.results[0].pose.pose.position
            assert (position.x, position.y) == (placed[detection.id].ground_position.x,
                                                placed[detection.id].ground_position.y)
    assert sum(len(a.detections) for a in got["3d"]) > 0
    # ~/tracks: the box in bbox, no pose pretending to be 3-D.
    assert all(d.results[0].pose.pose.position.x == 0.0 for m in got["tracks"] for d in m.detections)
    assert any(m.ns == "ground" for array in got["markers"] for m in array.markers)

# SPDX-License-Identifier: Apache-2.0
"""What a planner-side subscriber gets from tracker_node: every TrackedObject field, markers, classes, timeouts."""

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("vision_msgs.msg")
msgs = pytest.importorskip("cnn_fct_tracker_msgs.msg")

from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import CameraInfo  # noqa: E402
from vision_msgs.msg import Detection2DArray, Detection3DArray  # noqa: E402
from visualization_msgs.msg import Marker, MarkerArray  # noqa: E402

from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.nodes.tracker_node import TrackerNode  # noqa: E402

from .test_nodes import RELIABLE, header  # noqa: E402

TrackedObject = msgs.TrackedObject
#: What camera drivers publish camera_info with (sensor data QoS): it must reach the node.
BEST_EFFORT = QoSProfile(depth=5, reliability=ReliabilityPolicy.BEST_EFFORT)
CAMERA = CameraInfo(width=640, height=480, distortion_model="plumb_bob", d=[0.0] * 5,
                    k=[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0])


def labelled(boxes_tlwh, labels, frame, score=0.9):
    """Build a Detection2DArray as a third-party detector sends it: string labels, one hypothesis each."""
    msg = Detection2DArray(header=header(frame))
    msg.detections = [conv._detection(msg.header, np.asarray(box, float), score, label, "")
                      for box, label in zip(boxes_tlwh, labels)]
    return msg


def start(ros, *parameters):
    tracker = ros.add(TrackerNode(context=ros.context, parameter_overrides=[  # a replay: every frame answered
        Parameter("drop_when_busy", value=False), *parameters]))
    client = ros.node("planner")
    got = {"objects": [], "tracks": [], "markers": []}
    client.create_subscription(msgs.TrackedObjectArray, "/tracker_node/tracked_objects", got["objects"].append,
                               RELIABLE)
    client.create_subscription(Detection2DArray, "/tracker_node/tracks", got["tracks"].append, RELIABLE)
    client.create_subscription(MarkerArray, "/tracker_node/markers", got["markers"].append, 10)
    detections = client.create_publisher(Detection2DArray, "detections", RELIABLE)
    for publisher in (detections, tracker.outputs.objects, tracker.outputs.tracks):
        ros.wait_connected(publisher)
    ros.wait_connected(tracker.outputs.markers)
    return tracker, client, detections, got


def test_planner_receives_every_field_of_every_track(ros):
    tracker, _, detections, got = start(ros, Parameter("use_image", value=False), Parameter("min_hits", value=2),
                                        Parameter("frame_rate", value=25.0))
    for frame in range(8):  # a person walking right at 4 px a frame (100 px/s), a car standing still
        boxes, labels = [[100 + 4 * frame, 50, 20, 40], [300, 200, 60, 30]], ["person", "car"]
        if frame == 7:
            boxes, labels = boxes[1:], labels[1:]  # the person is missed: lost, not reported
        detections.publish(labelled(boxes, labels, frame))
    assert ros.spin_until(lambda: len(got["objects"]) == 8 and len(got["tracks"]) == 8)
    first, last = got["objects"][0], got["objects"][-1]
    assert len(first.session) == 32 and {m.session for m in got["objects"]} == {first.session}
    assert last.header.stamp == header(7).stamp and last.header.frame_id == "cam"
    by_id = {o.id: o for o in last.objects}
    person, car = by_id[1], by_id[2]
    assert (person.class_id, car.class_id) == ("person", "car")  # labels pass through
    assert person.state == TrackedObject.STATE_LOST and car.state == TrackedObject.STATE_CONFIRMED
    assert person.hits == 7 and car.hits == 8
    assert math.isclose(car.age, 7 / 25) and math.isclose(person.time_since_update, 1 / 25)
    assert car.time_since_update == 0.0
    assert 50.0 < person.velocity_x < 110.0 and abs(car.velocity_x) < 5.0  # converging on 100 px/s and 0
    assert (car.bbox.center.position.x, car.bbox.size_x, car.bbox.size_y) == (330.0, 60.0, 30.0)
    covariance = np.array(car.image_covariance).reshape(4, 4)
    assert np.all(np.linalg.eigvalsh(covariance) > 0) and np.allclose(covariance, covariance.T)
    # No camera geometry: ground fields explicitly invalid, NaN, never zeros.
    assert last.ground_frame_id == "" and not car.ground_valid
    assert math.isnan(car.ground_position.x) and np.isnan(car.ground_covariance).all()
    # The interoperable output carries the reported tracks only, with their labels; the box in bbox and the 3-D
    # pose left empty (vision_msgs means a pose in space there, not pixels).
    reported = got["tracks"][-1].detections
    assert [(d.id, d.results[0].hypothesis.class_id) for d in reported] == [("2", "car")]
    assert (reported[0].bbox.center.position.x, reported[0].bbox.size_x) == (330.0, 60.0)
    pose = reported[0].results[0].pose
    assert (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) == (0.0, 0.0, 0.0)
    assert not np.any(pose.covariance) and pose.pose.orientation.w == 1.0  # the message's default
    # The first frame: both confirmed at once; tentative tracks show up in the rich output as such.
    assert [o.state for o in first.objects] == [TrackedObject.STATE_CONFIRMED] * 2
    assert got["markers"], "markers are published while someone subscribes"
    markers = got["markers"][-1].markers
    assert markers[0].action == Marker.DELETEALL
    assert {m.ns for m in markers[1:]} == {"image"} and any(m.text == "2 car" for m in markers)


def test_classes_never_mix_and_the_filter_drops_others(ros):
    tracker, _, detections, got = start(ros, Parameter("use_image", value=False), Parameter("min_hits", value=1),
                                        Parameter("classes", value="person, bicycle"))
    for frame in range(4):  # a bicycle and a car at the same place as a person: three classes on one spot
        detections.publish(labelled([[100, 50, 20, 40]] * 3, ["person", "bicycle", "car"], frame))
    assert ros.spin_until(lambda: len(got["objects"]) == 4)
    objects = got["objects"][-1].objects
    assert sorted((o.id, o.class_id) for o in objects) == [(1, "person"), (2, "bicycle")]
    assert all(o.state == TrackedObject.STATE_CONFIRMED and o.hits == 4 for o in objects)
    assert tracker.counters["filtered_class"] == 4


def test_ground_positions_from_a_best_effort_camera_info_and_the_mounting(ros):
    tracker, client, detections, got = start(
        ros, Parameter("use_image", value=False), Parameter("ground.enabled", value=True),
        Parameter("ground.height_m", value=2.0), Parameter("ground.pitch_deg", value=30.0),
        Parameter("ground.frame_id", value="base_footprint"))
    client.create_subscription(Detection3DArray, "/tracker_node/detections_3d", got.setdefault("3d", []).append,
                               RELIABLE)
    ros.wait_connected(tracker.outputs.detections_3d)
    info = client.create_publisher(CameraInfo, "camera_info", BEST_EFFORT)  # beside the image topic, "image"
    ros.wait_connected(info)
    info.publish(CAMERA)
    assert ros.spin_until(lambda: tracker.outputs.ground.projector is not None)
    # Feet at the principal point: on the optical axis, h / tan(pitch) ahead, straight in front.
    detections.publish(labelled([[300, 140, 40, 100]], ["person"], 0))
    assert ros.spin_until(lambda: len(got["objects"]) == 1 and len(got["3d"]) == 1)
    message = got["objects"][0]
    person = message.objects[0]
    assert message.ground_frame_id == "base_footprint" and person.ground_valid
    assert math.isclose(person.ground_position.x, 2.0 / math.tan(math.radians(30.0)), abs_tol=1e-6)
    assert abs(person.ground_position.y) < 1e-6 and person.ground_position.z == 0.0
    covariance = np.array(person.ground_covariance).reshape(4, 4)
    assert covariance[0, 0] > 0 and covariance[1, 1] > 0 and np.isfinite(covariance).all()
    # The standard 3-D output: the same track, position and covariance, in the ground frame at the image's stamp.
    array = got["3d"][0]
    assert array.header.frame_id == "base_footprint" and array.header.stamp == header(0).stamp
    (detection,) = array.detections
    assert detection.id == str(person.id) and detection.header == array.header
    assert detection.results[0].hypothesis.class_id == "person"
    pose = detection.results[0].pose
    assert (pose.pose.position.x, pose.pose.position.y, pose.pose.position.z) == (
        person.ground_position.x, person.ground_position.y, 0.0)
    pose_covariance = np.array(pose.covariance).reshape(6, 6)
    np.testing.assert_array_equal(pose_covariance[:2, :2], covariance[:2, :2])
    assert pose_covariance[2, 2] == 0.0 and np.all(np.diag(pose_covariance)[3:] == conv.UNKNOWN_ROTATION_VARIANCE)
    assert ros.spin_until(lambda: any(m.ns == "ground" for a in got["markers"] for m in a.markers))


def diagnostics_of(ros, client, node_name="/tracker_node"):
    """Collect the statuses ``node_name`` publishes on ``/diagnostics`` (a list that fills while spinning)."""
    statuses = []
    client.create_subscription(DiagnosticArray, "/diagnostics", lambda m: statuses.extend(
        s for s in m.status if s.name == node_name), 10)
    return statuses


def test_ground_without_camera_info_warns_naming_the_topic(ros):
    tracker, client, detections, got = start(
        ros, Parameter("use_image", value=False), Parameter("ground.enabled", value=True),
        Parameter("ground.camera_info_timeout", value=0.5),
        Parameter("diagnostics.input_stale_warn_seconds", value=0.0))  # no detections here: not a fault
    statuses = diagnostics_of(ros, client)
    assert ros.spin_until(lambda: any(s.level == b"\x01" for s in statuses), timeout=5.0), statuses
    warned = next(s for s in statuses if s.level == b"\x01")
    assert "no usable camera_info on /camera_info for" in warned.message, warned.message
    values = {v.key: v.value for v in warned.values}
    assert values["ground_problems"].startswith("no usable camera_info on /camera_info")
    # It comes: OK again (ground positions from now on).
    info = client.create_publisher(CameraInfo, "/camera_info", BEST_EFFORT)
    assert ros.spin_until(lambda: info.publish(CAMERA) or tracker.outputs.ground.projector is not None)
    statuses.clear()
    assert ros.spin_until(lambda: len(statuses) >= 2, timeout=5.0)
    assert statuses[-1].level == b"\x00" and "camera_info" not in statuses[-1].message, statuses[-1]


def test_target_frame_without_tf_warns_naming_the_frames_and_stays_in_the_base_frame(ros):
    tracker, client, detections, got = start(
        ros, Parameter("use_image", value=False), Parameter("ground.enabled", value=True),
        Parameter("ground.height_m", value=2.0), Parameter("ground.pitch_deg", value=30.0),
        Parameter("ground.target_frame", value="odom"), Parameter("ground.tf_timeout", value=0.3),
        Parameter("diagnostics.input_stale_warn_seconds", value=0.0))
    statuses = diagnostics_of(ros, client)
    info = client.create_publisher(CameraInfo, "camera_info", BEST_EFFORT)
    assert ros.spin_until(lambda: info.publish(CAMERA) or tracker.outputs.ground.projector is not None)
    frame = [0]

    def one_frame():
        detections.publish(labelled([[300, 140, 40, 100]], ["person"], frame[0]))
        frame[0] += 1
        return ros.spin_until(lambda: len(got["objects"]) == frame[0], timeout=2.0)

    assert one_frame()
    first = got["objects"][-1]  # tf has nothing: the mounting's base frame, said so
    assert first.ground_frame_id == "base_link" and first.objects[0].ground_valid
    assert math.isclose(first.objects[0].ground_position.x, 2.0 / math.tan(math.radians(30.0)), abs_tol=1e-6)
    assert ros.spin_until(lambda: one_frame() and any(s.level == b"\x01" for s in statuses), timeout=6.0)
    warned = next(s for s in statuses if s.level == b"\x01")
    assert "no transform odom <- base_link for" in warned.message and "(frame odom is unknown" in warned.message, \
        warned.message
    assert "base_link <- cam" not in warned.message  # no tf for the camera: the mounting, which is no fault


def test_tracks_do_not_wait_for_images_that_never_come(ros):
    tracker, _, detections, got = start(ros, Parameter("image_reliability", value="reliable"),
                                        Parameter("image_timeout", value=2.0), Parameter("min_hits", value=1))
    detections.publish(labelled([[100, 50, 20, 40]], ["person"], 0))
    # Held while images may still come, then released when the timeout passes, and never held again: each later
    # frame is answered well inside the timeout (half of it: room for a loaded machine, none for a hold).
    assert ros.spin_until(lambda: len(got["tracks"]) == 1, timeout=10.0)
    assert tracker.counters["image_timeouts"] == 1
    for frame in range(1, 4):
        detections.publish(labelled([[100 + frame, 50, 20, 40]], ["person"], frame))
        assert ros.spin_until(lambda: len(got["tracks"]) == frame + 1, timeout=1.0)
    assert [m.detections[0].id for m in got["tracks"]] == ["1"] * 4 and tracker.counters["image_timeouts"] == 1

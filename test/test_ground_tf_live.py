# SPDX-License-Identifier: Apache-2.0
"""tracker_node on a synthetic robot bag: ground positions in odom from /tf and /tf_static, the robot's motion removed.

The bag (``tf_scene``: a robot driving an arc in odom past a person standing still and two walking) holds what a
robot records: ``/tf_static`` (base_link -> camera_optical_frame, transient local), ``/tf`` (odom -> base_link at
50 Hz), ``/camera/camera_info`` (best effort, as camera drivers publish it) and the detections of the camera's
frames (``header.frame_id`` the optical frame). ``bag_player`` plays it into two tracker_nodes in this process:
``tracker_odom`` (``ground.target_frame: odom``, its mounting parameters deliberately wrong: the camera's pose must
come from tf) and ``tracker_base`` (no target frame, the right mounting: the present behaviour, in base_link).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("tf2_msgs.msg")
pytest.importorskip("rosbags")
msgs = pytest.importorskip("cnn_fct_tracker_msgs.msg")

from rclpy.parameter import Parameter  # noqa: E402
from vision_msgs.msg import Detection3DArray  # noqa: E402

from cnn_fct_tracker import bags  # noqa: E402
from cnn_fct_tracker import ros_conversions as conv  # noqa: E402
from cnn_fct_tracker.core.transforms import Transform  # noqa: E402
from cnn_fct_tracker.nodes.bag_player import BagPlayer  # noqa: E402
from cnn_fct_tracker.nodes.tracker_node import TrackerNode  # noqa: E402
from test import tf_scene  # noqa: E402
from test.bag_tools import qos  # noqa: E402
from test.test_nodes import RELIABLE  # noqa: E402

FRAMES = 90  # 3 s at 30 FPS
DETECTION_LATENCY_NS = 30_000_000  # detections are logged after their image: as a detector publishes them


def write_robot_bag(path, scene: tf_scene.MovingScene):
    """Write the scene as a rosbag2 folder (see the module docstring)."""
    from rosbags.rosbag2 import StoragePlugin, Writer

    store = bags.typestore()
    t = store.types
    intrinsics, base_T_optical = tf_scene.camera()

    def header(stamp_ns, frame_id):
        return t["std_msgs/msg/Header"](stamp=t["builtin_interfaces/msg/Time"](
            sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000), frame_id=frame_id)

    def tf_message(stamp_ns, parent, child, transform):
        return t["tf2_msgs/msg/TFMessage"](transforms=[t["geometry_msgs/msg/TransformStamped"](
            header=header(stamp_ns, parent), child_frame_id=child, transform=t["geometry_msgs/msg/Transform"](
                translation=t["geometry_msgs/msg/Vector3"](*transform.translation),
                rotation=t["geometry_msgs/msg/Quaternion"](*transform.rotation)))])

    messages = [("/tf_static", int(scene.stamps_ns[0]) - 200_000_000,
                 tf_message(0, tf_scene.BASE, tf_scene.CAMERA_FRAME, Transform.from_matrix(base_T_optical)))]
    messages += [("/tf", int(s), tf_message(int(s), tf_scene.WORLD, tf_scene.BASE, scene.robot(int(s))))
                 for s in scene.tf_stamps_ns]
    k = intrinsics.K.reshape(-1).tolist()
    for stamp, boxes in zip(scene.stamps_ns.tolist(), scene.boxes_tlwh):
        frame_header = header(stamp, tf_scene.CAMERA_FRAME)
        info = t["sensor_msgs/msg/CameraInfo"](
            header=frame_header, height=intrinsics.height, width=intrinsics.width, distortion_model="plumb_bob",
            d=np.array(intrinsics.D), k=np.array(k), r=np.eye(3).reshape(-1),
            p=np.array([k[0], 0, k[2], 0, 0, k[4], k[5], 0, 0, 0, 1, 0], float), binning_x=0, binning_y=0,
            roi=t["sensor_msgs/msg/RegionOfInterest"](x_offset=0, y_offset=0, height=0, width=0, do_rectify=False))
        messages.append(("/camera/camera_info", stamp, info))
        visible = np.isfinite(boxes[:, 0])
        messages.append(("/detections", stamp + DETECTION_LATENCY_NS, bags.detection_array(
            store, frame_header, boxes[visible], np.full(int(visible.sum()), 0.9), [""] * int(visible.sum()))))
    types = {"/tf_static": "tf2_msgs/msg/TFMessage", "/tf": "tf2_msgs/msg/TFMessage",
             "/camera/camera_info": "sensor_msgs/msg/CameraInfo", "/detections": "vision_msgs/msg/Detection2DArray"}
    offered = {"/tf_static": [qos("reliable", "transient_local", 1)], "/tf": [qos("reliable", "volatile", 100)],
               "/camera/camera_info": [qos("best_effort", "volatile", 5)], "/detections": [qos("reliable", "volatile")]}
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as writer:
        connections = {topic: writer.add_connection(topic, kind, typestore=store, offered_qos_profiles=offered[topic])
                       for topic, kind in types.items()}
        for topic, log_ns, msg in sorted(messages, key=lambda m: m[1]):
            writer.write(connections[topic], int(log_ns), store.serialize_cdr(msg, types[topic]))
    return path


def tracker(ros, name, *parameters):
    common = [Parameter("use_image", value=False), Parameter("ground.enabled", value=True),
              Parameter("frame_rate", value=30.0), Parameter("drop_when_busy", value=False)]  # every frame tracked
    return ros.add(TrackerNode(context=ros.context, parameter_overrides=common + list(parameters),
                               cli_args=["--ros-args", "-r", f"__node:={name}", "-r", "image:=/camera/image_raw"]))


def standing_rows(messages, scene, frame_of):
    """Return the standing person's confirmed objects: (frame, x, y, vx, vy), by nearest true person at that frame."""
    rows = []
    for message in messages:
        frame = frame_of[conv.stamp_to_ns(message.header.stamp)]
        truth = scene.positions_odom[frame] if message.ground_frame_id == tf_scene.WORLD else \
            scene.positions_base[frame]
        for obj in message.objects:
            if obj.ground_valid and obj.state == msgs.TrackedObject.STATE_CONFIRMED and obj.age >= 0.5:
                xy = np.array([obj.ground_position.x, obj.ground_position.y])
                if int(np.argmin(np.hypot(*(truth - xy).T))) == tf_scene.STANDING:
                    rows.append((frame, *xy, obj.ground_velocity.x, obj.ground_velocity.y))
    return np.array(rows)


def test_a_standing_person_stays_put_in_odom_on_the_robot_bag(ros, tmp_path):
    scene = tf_scene.moving_scene(seed=0, num_frames=FRAMES)
    bag = write_robot_bag(tmp_path / "robot", scene)
    mounting = [Parameter("ground.height_m", value=1.2), Parameter("ground.pitch_deg", value=8.0),
                Parameter("ground.x_m", value=0.3)]
    odom = tracker(ros, "tracker_odom", Parameter("ground.target_frame", value="odom"),
                   Parameter("ground.height_m", value=2.0), Parameter("ground.pitch_deg", value=20.0))  # wrong: tf's
    base = tracker(ros, "tracker_base", *mounting)
    client = ros.node("planner")
    got = {"odom": [], "base": [], "3d": []}
    for key, topic, kind in (("odom", "/tracker_odom/tracked_objects", msgs.TrackedObjectArray),
                             ("base", "/tracker_base/tracked_objects", msgs.TrackedObjectArray),
                             ("3d", "/tracker_odom/detections_3d", Detection3DArray)):
        client.create_subscription(kind, topic, got[key].append, RELIABLE)
    for publisher in (odom.outputs.objects, base.outputs.objects, odom.outputs.detections_3d):
        ros.wait_connected(publisher)
    wait_for = "/detections=2,/tf=1,/tf_static=1,/camera/camera_info=2"  # tf: only tracker_odom listens
    player = ros.add(BagPlayer(context=ros.context, parameter_overrides=[Parameter(k, value=v) for k, v in {
        "bag_path": str(bag), "publish_clock": False, "settle": 0.5, "wait_for": wait_for}.items()]))
    assert ros.spin_until(lambda: player.finished and len(got["odom"]) == len(got["base"]) == FRAMES, timeout=60.0), \
        (player.finished, len(got["odom"]), len(got["base"]))
    frame_of = {int(s): k for k, s in enumerate(scene.stamps_ns)}
    # camera_info from a best-effort publisher arrived (ground_valid); tf's camera pose and robot, not the mounting.
    assert {m.ground_frame_id for m in got["odom"][5:]} == {"odom"} and odom.outputs.ground.projector is not None
    in_odom = standing_rows(got["odom"], scene, frame_of)
    errors = np.hypot(*(in_odom[:, 1:3] - scene.positions_odom[in_odom[:, 0].astype(int), tf_scene.STANDING]).T)
    rmse = math.sqrt((errors ** 2).mean())
    # Measured: RMSE 0.071 m, worst 0.30 m over 75 frames (at 7-9 m; 1 px of foot height is 13 cm of range at 9 m),
    # the very numbers of the same 90 frames through the core alone (test_ground_tf.run_scene).
    assert len(in_odom) >= 60 and rmse < 0.1 and errors.max() < 0.35, (len(in_odom), rmse, errors.max())
    assert np.sqrt((in_odom[:, 3:5] ** 2).sum(axis=1).mean()) < 0.15  # its speed in odom (measured 0.049 m/s)
    # The same person in base_link (the present output) moves with the robot: about 2 m over the 2.5 s.
    in_base = standing_rows(got["base"], scene, frame_of)
    assert {m.ground_frame_id for m in got["base"][5:]} == {"base_link"}
    assert np.hypot(*(in_base[-1, 1:3] - in_base[0, 1:3])) > 1.5
    # The standard 3-D output says the same, in odom at the image's stamps (its last array is published after the
    # tracks of the same frame, so it may still be on its way).
    last = got["odom"][-1]
    last_ns = conv.stamp_to_ns(last.header.stamp)
    assert ros.spin_until(lambda: any(conv.stamp_to_ns(a.header.stamp) == last_ns for a in got["3d"]), timeout=10.0)
    array = {conv.stamp_to_ns(a.header.stamp): a for a in got["3d"]}[last_ns]
    assert array.header.frame_id == "odom"
    positions = {d.id: d.results[0].pose.pose.position for d in array.detections}
    for obj in last.objects:
        if obj.state == msgs.TrackedObject.STATE_CONFIRMED and obj.ground_valid:
            assert (positions[str(obj.id)].x, positions[str(obj.id)].y) == (obj.ground_position.x,
                                                                             obj.ground_position.y)

# SPDX-License-Identifier: Apache-2.0
"""The Fast DDS profile for images (dds.LARGE_DATA_PROFILE): when it applies, and a 900 KB image through it."""

import subprocess
import sys

import pytest

from cnn_fct_tracker import dds
from test.conftest import REPO, private_domain_environment

BOTH = set(dds.PROFILE_VARIABLES)


def test_the_profile_applies_unless_the_user_chose_another(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    given = dds.large_data_environment({})
    assert set(given) == BOTH and all(value == str(dds.LARGE_DATA_PROFILE) for value in given.values())
    assert dds.large_data_environment({"RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"}) == given
    for env in ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/etc/mine.xml"}, {"FASTDDS_DEFAULT_PROFILES_FILE": "/etc/x.xml"},
                {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}, {dds.PROFILE_SWITCH: "off"}, {dds.PROFILE_SWITCH: "0"}):
        assert dds.large_data_environment(env) == {}, env
    (tmp_path / "DEFAULT_FASTRTPS_PROFILES.xml").write_text("<profiles/>")  # what Fast DDS would read itself
    assert dds.large_data_environment({}) == {}


def test_graph_runs_get_it_and_many_processes_keep_it_beside_their_peers(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("FASTRTPS_DEFAULT_PROFILES_FILE", raising=False)
    monkeypatch.delenv("FASTDDS_DEFAULT_PROFILES_FILE", raising=False)
    env = dds.ros_environment(domain_id=7)
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(dds.LARGE_DATA_PROFILE)
    many = dds.many_process_environment(env, 40, tmp_path)  # replaces ours (not a user's), still with the segment
    profile = tmp_path / "fastdds_loopback_peers.xml"
    assert {many[name] for name in BOTH} == {str(profile)}
    assert "<segment_size>8388608</segment_size>" in profile.read_text()
    assert "<segment_size>8388608</segment_size>" in dds.LARGE_DATA_PROFILE.read_text()


PAIR = r"""
import sys, time
import numpy as np
import rclpy
from rclpy.qos import QoSProfile
from sensor_msgs.msg import Image
from cnn_fct_tracker.dds import use_large_data_profile

use_large_data_profile()
rclpy.init()
node = rclpy.create_node("profile_" + sys.argv[1])
pixels = np.random.default_rng(3).integers(0, 256, (480, 640, 3), dtype=np.uint8)
if sys.argv[1] == "pub":
    publisher = node.create_publisher(Image, "/profile_image", QoSProfile(depth=5))
    msg = Image(height=480, width=640, encoding="bgr8", step=1920, data=pixels.tobytes())
    deadline = time.monotonic() + 60
    while publisher.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.05)
    for _ in range(40):
        publisher.publish(msg)
        time.sleep(0.05)
else:
    got = []
    node.create_subscription(Image, "/profile_image", got.append, QoSProfile(depth=5))
    deadline = time.monotonic() + 60
    while not got and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    same = bool(got) and np.array_equal(np.frombuffer(got[0].data, np.uint8).reshape(480, 640, 3), pixels)
    print("received" if same else "missing")
"""


def test_a_900_kb_image_crosses_processes_intact_with_the_profile():
    """Both processes read the shipped profile (Fast DDS logs XMLPARSER errors for a file it cannot use)."""
    pytest.importorskip("rclpy")
    env = {**private_domain_environment(), dds.PROFILE_SWITCH: "on"}
    for name in BOTH:
        env.pop(name, None)
    subscriber = subprocess.Popen([sys.executable, "-c", PAIR, "sub"], cwd=REPO, env=env, text=True,
                                  stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    publisher = subprocess.run([sys.executable, "-c", PAIR, "pub"], cwd=REPO, env=env, text=True,
                               capture_output=True, timeout=120)
    out, err = subscriber.communicate(timeout=120)
    assert publisher.returncode == 0 and subscriber.returncode == 0, publisher.stderr[-1500:] + err[-1500:]
    assert out.strip() == "received"
    assert "XMLPARSER" not in publisher.stderr + err and "Error" not in publisher.stderr + err

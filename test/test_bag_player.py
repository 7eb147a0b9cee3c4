# SPDX-License-Identifier: Apache-2.0
"""bag_player on bags other tools write: bare mcap, unknown types, topic filter and remap, recorded QoS, errors.

In-process: the player and real subscribers in one executor, over Fast DDS on loopback (own domain).
As a process: exit codes and the one line a bad bag gets.
"""

import importlib.util
import json
import subprocess
import sys
import time

import pytest

rclpy = pytest.importorskip("rclpy")
pytest.importorskip("rosbags")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402
from vision_msgs.msg import Detection2DArray  # noqa: E402

from cnn_fct_tracker.nodes.bag_player import BagPlayer  # noqa: E402
from test import bag_tools  # noqa: E402
from test.conftest import private_domain_environment  # noqa: E402

RELIABLE = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
HAS_TF2_MSGS = importlib.util.find_spec("tf2_msgs") is not None


def player(context, bag, **parameters):
    """Make a BagPlayer on ``bag`` that starts at once (no settle) unless told otherwise."""
    values = {"bag_path": str(bag), "settle": 0.0, "publish_clock": False, **parameters}
    return BagPlayer(context=context, parameter_overrides=[Parameter(k, value=v) for k, v in values.items()])


def spin_until(context, nodes, condition, timeout=15.0) -> bool:
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and not condition():
        executor.spin_once(timeout_sec=0.05)
    executor.shutdown()
    return condition()


def listen(node, msg_type, topic, qos=RELIABLE) -> list:
    received = []
    node.create_subscription(msg_type, topic, received.append, qos)
    return received


def test_bare_mcap_plays_and_unknown_types_are_skipped_with_one_warning_each(context, tmp_path, capfd):
    bag = bag_tools.bare_mcap(bag_tools.write_bag(tmp_path / "bag"))
    listener = rclpy.create_node("listener", context=context)
    images, chatter = listen(listener, Image, bag_tools.IMAGE), listen(listener, String, bag_tools.CHATTER)
    # Waits for our subscriber (and its own publisher) on the chatter topic before playing.
    node = player(context, bag, wait_for=f"{bag_tools.CHATTER}=1", exit_when_done=False)
    try:
        assert spin_until(context, [node, listener], lambda: node.finished and len(images) == len(chatter) == 5)
        skipped = {bag_tools.MADE_UP: bag_tools.MADE_UP_TYPE} | ({} if HAS_TF2_MSGS else
                                                                 {bag_tools.TF: "tf2_msgs/msg/TFMessage"})
        assert node.skipped == skipped and sorted(node.publishers_by_topic) == sorted(
            {bag_tools.IMAGE, bag_tools.CHATTER, bag_tools.TF} - set(skipped))
        assert node.published == 5 * len(node.publishers_by_topic)
    finally:
        node.destroy_node()
        listener.destroy_node()
    assert [m.data for m in chatter] == [f"hello {k}" for k in range(5)]
    assert [(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.width, m.height, m.data[0]) for m in images] \
        == [(bag_tools.START_NS + k * bag_tools.STEP_NS, 4, 3, k) for k in range(5)]
    log = capfd.readouterr().err
    for topic, msgtype in skipped.items():
        assert log.count(f"skipping topic {topic}: its type {msgtype} is not installed") == 1, log


def test_topic_filter_and_remap(context, tmp_path):
    bag = bag_tools.write_bag(tmp_path / "bag", storage="sqlite3")
    listener = rclpy.create_node("listener", context=context)
    renamed, original = listen(listener, String, "/renamed"), listen(listener, String, bag_tools.CHATTER)
    images = listen(listener, Image, bag_tools.IMAGE)
    node = player(context, bag, topics=f"{bag_tools.CHATTER}, camera/image_raw", remap="chatter:=/renamed",
                  wait_for="/renamed=1")
    try:
        assert spin_until(context, [node, listener], lambda: node.finished and len(renamed) == len(images) == 5)
        assert sorted(node.publishers_by_topic) == [bag_tools.IMAGE, bag_tools.CHATTER] and node.skipped == {}
        assert listener.count_publishers("/renamed") == 1 and listener.count_publishers(bag_tools.CHATTER) == 0
    finally:
        node.destroy_node()
        listener.destroy_node()
    assert [m.data for m in renamed] == [f"hello {k}" for k in range(5)] and original == []


def test_the_player_sleeps_until_each_message_is_due(context, tmp_path):
    """Between messages it does not poll: about one wake-up per message time, each message on its schedule."""
    bag = bag_tools.write_bag(tmp_path / "bag", count=5, topics=(bag_tools.CHATTER,))
    listener = rclpy.create_node("listener", context=context)
    arrivals = []
    listener.create_subscription(String, bag_tools.CHATTER, lambda m: arrivals.append(time.monotonic()), RELIABLE)
    node = player(context, bag, wait_for=f"{bag_tools.CHATTER}=1", exit_when_done=False)
    try:
        assert spin_until(context, [node, listener], lambda: node.finished and len(arrivals) == 5)
    finally:
        node.destroy_node()
        listener.destroy_node()
    step = bag_tools.STEP_NS / 1e9
    gaps = [b - a for a, b in zip(arrivals, arrivals[1:])]
    assert all(abs(gap - step) < 0.5 * step for gap in gaps), gaps  # on the bag's schedule
    # Polling every 2 ms would be about 2 * step / 0.002 wake-ups a message; sleeping, 1-3 (the cap is 0.1 s).
    assert 5 <= node.playing_wakeups <= 5 * (2 + int(step / 0.1)), node.playing_wakeups


def test_loop_plays_the_bag_again_on_its_schedule(context, tmp_path):
    bag = bag_tools.write_bag(tmp_path / "bag", count=3, topics=(bag_tools.CHATTER,))
    listener = rclpy.create_node("listener", context=context)
    chatter = listen(listener, String, bag_tools.CHATTER)
    node = player(context, bag, loop=True, rate=4.0, start_offset=0.1, wait_for=f"{bag_tools.CHATTER}=1")
    try:
        assert spin_until(context, [node, listener], lambda: len(chatter) >= 5)
        assert not node.finished
    finally:
        node.destroy_node()
        listener.destroy_node()
    assert [m.data for m in chatter[:5]] == ["hello 1", "hello 2", "hello 1", "hello 2", "hello 1"]


def test_recorded_qos_is_offered_and_the_default_stays_reliable(context, tmp_path):
    offered = {bag_tools.CHATTER: [bag_tools.qos("reliable", "transient_local")],
               bag_tools.IMAGE: [bag_tools.qos("best_effort", "volatile")]}
    bag = bag_tools.write_bag(tmp_path / "bag", topics=(bag_tools.IMAGE, bag_tools.CHATTER, bag_tools.MADE_UP),
                              offered=offered)
    node = player(context, bag, qos_depth=50)
    try:
        qos = {topic: publisher.qos_profile for topic, publisher in node.publishers_by_topic.items()}
        assert (qos[bag_tools.CHATTER].reliability, qos[bag_tools.CHATTER].durability, qos[bag_tools.CHATTER].depth) \
            == (ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 50)
        assert qos[bag_tools.IMAGE].reliability == ReliabilityPolicy.BEST_EFFORT
        assert spin_until(context, [node], lambda: node.finished)
        # Transient local for real: a subscriber that joins after the playback still gets every message.
        late = rclpy.create_node("late", context=context)
        history = listen(late, String, bag_tools.CHATTER, QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE,
                                                                     durability=DurabilityPolicy.TRANSIENT_LOCAL))
        assert spin_until(context, [node, late], lambda: len(history) == 5)
        late.destroy_node()
    finally:
        node.destroy_node()
    unrecorded = player(context, bag_tools.write_bag(tmp_path / "plain", topics=(bag_tools.IMAGE,)))
    profile = unrecorded.publishers_by_topic[bag_tools.IMAGE].qos_profile
    assert (profile.reliability, profile.durability, profile.depth) == (ReliabilityPolicy.RELIABLE,
                                                                        DurabilityPolicy.VOLATILE, 100)
    unrecorded.destroy_node()
    # Overridden: a graph whose nodes subscribe reliably can play a bag recorded best effort.
    overridden = player(context, bag, qos_reliability="reliable", qos_durability="volatile")
    profiles = {topic: publisher.qos_profile for topic, publisher in overridden.publishers_by_topic.items()}
    assert {(q.reliability, q.durability) for q in profiles.values()} == {(ReliabilityPolicy.RELIABLE,
                                                                          DurabilityPolicy.VOLATILE)}
    overridden.destroy_node()


@pytest.mark.parametrize("parameters, named", [
    (dict(topics="/nothing"), "topics entry '/nothing' is not a topic of the bag"),
    (dict(topics="a b"), "topics entry 'a b' is not a topic name"),
    (dict(remap="/chatter=/x"), "remap entry '/chatter=/x' is not FROM:=TO"),
    (dict(remap="/nothing:=/x"), "remap entry '/nothing:=/x': /nothing is not a topic"),
    (dict(remap="/chatter:=/bad topic"), "remap entry '/bad topic' is not a topic name"),
    (dict(topics=bag_tools.MADE_UP), "has no playable topic"),
    (dict(start_offset=5.0), "start offset 5 s lies beyond the last message"),
    (dict(qos_reliability="sometimes"), "parameter qos_reliability must be one of recorded, reliable, best_effort"),
    (dict(answer_topic="/tracks", frame_topic="/nothing"), "frame_topic '/nothing' is not a played topic"),
    (dict(answer_topic="/tracks"), "frame_topic '' is not a played topic"),
    (dict(answer_topic="/tracks", frame_topic=bag_tools.IMAGE, max_unanswered=0), "max_unanswered"),
])
def test_bad_parameters_are_one_error_naming_the_entry(context, tmp_path, parameters, named):
    bag = bag_tools.write_bag(tmp_path / "bag")
    with pytest.raises(ValueError, match=named):
        player(context, bag, **parameters)


@pytest.mark.parametrize("make, named", [
    (lambda p: p / "missing.mcap", "no such bag"),
    (lambda p: bag_tools.write_bag(p / "empty", count=0), "holds no messages"),
    (lambda p: bag_tools.write_bag(p / "odd", topics=(bag_tools.MADE_UP,)), "has no playable topic"),
])
def test_a_bag_that_cannot_play_is_a_value_error_naming_it(context, tmp_path, make, named):
    bag = make(tmp_path)
    with pytest.raises(ValueError, match=named) as error:
        player(context, bag)
    assert str(bag) in str(error.value)


def run_player(bag, tmp_path, *parameters):
    command = [sys.executable, "-m", "cnn_fct_tracker.nodes.bag_player", "--ros-args", "-p", f"bag_path:={bag}",
               "-p", "exit_when_done:=true", "-p", "settle:=0.0", *parameters]
    return subprocess.run(command, capture_output=True, text=True, timeout=120, cwd=tmp_path,
                          env=private_domain_environment())


@pytest.mark.slow
def test_player_process_plays_a_bare_mcap_and_stops_cleanly_at_damage(tmp_path):
    bag = bag_tools.bare_mcap(bag_tools.write_bag(tmp_path / "bag", count=8, size=(640, 480),
                                                  topics=(bag_tools.IMAGE, bag_tools.MADE_UP)))
    log = tmp_path / "published.json"
    done = run_player(bag, tmp_path, "-p", f"publish_log_path:={log}", "-p", "rate:=10.0")
    assert done.returncode == 0, done.stderr
    assert sorted(json.loads(log.read_text())[bag_tools.IMAGE]) == [
        str(bag_tools.START_NS + k * bag_tools.STEP_NS) for k in range(8)]
    assert done.stderr.count(f"skipping topic {bag_tools.MADE_UP}") == 1
    bag_tools.corrupt_last_chunk(bag)
    broken = run_player(bag, tmp_path, "-p", f"publish_log_path:={log}", "-p", "rate:=10.0")
    assert broken.returncode == 2 and "Traceback" not in broken.stderr, broken.stderr
    assert f"{bag}: cannot read bag" in broken.stderr and "stopped after" in broken.stderr
    assert 0 < len(json.loads(log.read_text())[bag_tools.IMAGE]) < 8  # what came before the damage was played
    missing = run_player(tmp_path / "nope.mcap", tmp_path)
    assert missing.returncode == 2 and "Traceback" not in missing.stderr
    assert f"cannot start: {tmp_path / 'nope.mcap'}: no such bag" in missing.stderr


class Answerer:
    """A stand-in tracker: takes the images, answers (a Detection2DArray with the image's header) when told."""

    def __init__(self, context, answer_all=False):
        self.node = rclpy.create_node("answerer", context=context)
        self.images, self.answer_all = [], answer_all
        self.publisher = self.node.create_publisher(Detection2DArray, "/tracks", RELIABLE)
        self.node.create_subscription(Image, bag_tools.IMAGE, self._image, RELIABLE)

    def _image(self, msg):
        self.images.append(msg)
        if self.answer_all:
            self.answer(msg)

    def answer(self, image):
        self.publisher.publish(Detection2DArray(header=image.header))


def paced_player(context, bag, **parameters):
    return player(context, bag, answer_topic="/tracks", frame_topic=bag_tools.IMAGE,
                  wait_for=f"{bag_tools.IMAGE}=1", exit_when_done=False, **parameters)


def test_a_paced_replay_holds_the_next_image_until_the_graph_answers(context, tmp_path):
    bag = bag_tools.write_bag(tmp_path / "bag", count=12, topics=(bag_tools.IMAGE, bag_tools.CHATTER))
    answerer = Answerer(context)
    chatter = listen(answerer.node, String, bag_tools.CHATTER)
    log = tmp_path / "published.json"
    node = paced_player(context, bag, rate=10.0, max_unanswered=3, publish_log_path=str(log))
    try:
        assert spin_until(context, [node, answerer.node], lambda: len(answerer.images) == 3)
        spin_until(context, [node, answerer.node], lambda: False, timeout=0.5)  # bag time would reach image 12
        assert len(answerer.images) == 3 and node.pacing.holding
        assert len(chatter) == 3  # the other topics wait in order behind the image
        answerer.answer(answerer.images[1])  # answers images 1 and 2
        assert spin_until(context, [node, answerer.node], lambda: len(answerer.images) == 5)
        spin_until(context, [node, answerer.node], lambda: False, timeout=0.3)
        assert len(answerer.images) == 5
        answerer.answer_all = True
        for image in answerer.images[2:]:
            answerer.answer(image)
        assert spin_until(context, [node, answerer.node], lambda: node.finished and len(answerer.images) == 12)
    finally:
        node.destroy_node()
        answerer.node.destroy_node()
    stamps = [conv_ns(image) for image in answerer.images]
    assert stamps == [bag_tools.START_NS + k * bag_tools.STEP_NS for k in range(12)]  # every image, in order
    pacing = json.loads(log.read_text())["pacing"]
    assert pacing["holds"] >= 2 and pacing["held_s"] > 0.7 and not pacing["timed_out"]
    assert pacing["max_unanswered"] == 3


def conv_ns(image) -> int:
    return image.header.stamp.sec * 1_000_000_000 + image.header.stamp.nanosec


def test_a_paced_replay_that_gets_no_answer_plays_on_after_the_timeout(context, tmp_path, capfd):
    bag = bag_tools.write_bag(tmp_path / "bag", count=6, topics=(bag_tools.IMAGE,))
    answerer = Answerer(context)
    node = paced_player(context, bag, rate=10.0, max_unanswered=2, answer_timeout=0.3)
    try:
        assert spin_until(context, [node, answerer.node], lambda: node.finished and len(answerer.images) == 6)
    finally:
        node.destroy_node()
        answerer.node.destroy_node()
    assert node.pacing.pacer.timed_out and node.pacing.pacer.holds == 1
    assert "no answer on /tracks for 0.3 s with 2 frames unanswered: playing on without pacing" in \
        capfd.readouterr().err


def test_the_players_own_answer_subscription_does_not_count_as_the_graphs(context, tmp_path):
    bag = bag_tools.write_bag(tmp_path / "bag", count=2, topics=(bag_tools.IMAGE,))
    answerer = Answerer(context, answer_all=True)  # publishes /tracks; nobody but the player subscribes it yet
    node = player(context, bag, answer_topic="/tracks", frame_topic=bag_tools.IMAGE, wait_for="/tracks=1",
                  exit_when_done=False)
    recorder = None
    try:
        spin_until(context, [node, answerer.node], lambda: False, timeout=1.0)
        assert node._start_wall is None and not answerer.images
        recorder = rclpy.create_node("recorder", context=context)
        listen(recorder, Detection2DArray, "/tracks")
        assert spin_until(context, [node, answerer.node, recorder], lambda: len(answerer.images) == 2)
    finally:
        node.destroy_node()
        answerer.node.destroy_node()
        if recorder is not None:
            recorder.destroy_node()

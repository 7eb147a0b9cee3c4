# SPDX-License-Identifier: Apache-2.0
"""Start the node graph as processes (what launch/pipeline.launch.py does, for installs without ros2launch).

bag_player -> segmentation_node -> detection_node -> tracker_node -> track_recorder, each a
separate process with the same params file, topics remapped to one another, stopped cleanly
with SIGINT (each node's main() then destroys the node and shuts rclpy down).

Several cameras: one such pipeline per ROS namespace (``/cam0``, ``/cam1``, ...; every remap is relative,
so the pipelines never see each other's topics). Where the processes run is a :class:`Deployment`: this machine
by default; the lab (``tools/cnn_fct_lab``) has one that runs them in network namespaces as separate hosts.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import random
import re
import shutil
import signal
import stat
import struct
import subprocess
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

import numpy as np

LOGGER = logging.getLogger(__name__)

#: executable -> Python module (the console scripts in setup.py run the same mains)
NODES = {
    "bag_player": "cnn_fct_tracker.nodes.bag_player",
    "segmentation_node": "cnn_fct_tracker.nodes.segmentation_node",
    "detection_node": "cnn_fct_tracker.nodes.detection_node",
    "tracker_node": "cnn_fct_tracker.nodes.tracker_node",
    "track_recorder": "cnn_fct_tracker.nodes.track_recorder",
}


class GraphError(ValueError):
    """A graph run that did not answer every frame (or could not run); the text says what was missing and why."""


#: Domains a ``cnn-fct`` run picks from (all valid on Linux with Fast DDS's default ports).
DOMAINS = range(1, 102)
#: The highest ROS_DOMAIN_ID a user may ask for.
MAX_DOMAIN_ID = 232
_HELD_DOMAINS: list[int] = []  # lock-file descriptors, held until this process exits


def reserve_domain(lock_dir: Path | None = None) -> int:
    """Pick a random ROS domain no other ``cnn-fct`` run on this machine holds, and hold it while this process lives.

    Each domain has a lock file in the temporary folder (an advisory ``flock``, released by the kernel when
    the process ends, however it ends), so two concurrent runs never share a domain and cross-talk.

    Raises
    ------
    GraphError
        Every domain of :data:`DOMAINS` is held.
    """
    import fcntl

    folder = Path(lock_dir or tempfile.gettempdir())
    candidates = list(DOMAINS)
    random.SystemRandom().shuffle(candidates)
    for domain in candidates:
        try:  # O_NOFOLLOW: a planted symlink is skipped, never followed
            descriptor = os.open(folder / f"cnn_fct_tracker.ros_domain.{domain}.lock",
                                 os.O_WRONLY | os.O_CREAT | os.O_NOFOLLOW, 0o600)
        except OSError:
            continue
        try:
            fcntl.flock(descriptor, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            os.close(descriptor)
            continue
        _HELD_DOMAINS.append(descriptor)
        return domain
    raise GraphError(f"every ROS domain {DOMAINS.start}-{DOMAINS.stop - 1} is held by another cnn-fct run")


def ros_environment(domain_id: int | None = None) -> dict[str, str]:
    """Return this process's environment with DDS confined to loopback, on a ROS domain of its own.

    The domain is ``domain_id`` if given, else ``ROS_DOMAIN_ID`` if the user set it, else a free one
    (:func:`reserve_domain`): two runs on one machine then never see each other's nodes.

    Raises
    ------
    ValueError
        ``domain_id`` (or ``ROS_DOMAIN_ID``) is not an integer in 0..232.
    """
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is None and env.get("ROS_DOMAIN_ID", "").strip():
        given, source = env["ROS_DOMAIN_ID"].strip(), "ROS_DOMAIN_ID"
    else:
        given, source = (domain_id if domain_id is not None else reserve_domain()), "--domain-id"
    try:
        domain = int(given)
    except ValueError:
        domain = -1
    if not 0 <= domain <= MAX_DOMAIN_ID:
        raise ValueError(f"{source} must be an integer in 0..{MAX_DOMAIN_ID}, got {given!r}")
    env["ROS_DOMAIN_ID"] = str(domain)
    env.setdefault("PYTHONUNBUFFERED", "1")
    return env


#: Participants rmw_fastrtps announces itself to on 127.0.0.1 under LOCALHOST discovery (its UDP transport's
#: ``maxInitialPeersRange``): past this many processes on one machine some never find each other.
LOCALHOST_PEERS = 32


def loopback_peers_profile(path: Path, peers: int) -> Path:
    """Write a Fast DDS XML profile letting each participant announce itself to ``peers`` local participants.

    A loopback-only UDP transport (127.0.0.1) with a larger ``maxInitialPeersRange``, so that more than
    :data:`LOCALHOST_PEERS` processes (eight cameras are 40) all discover each other; nothing leaves the machine.
    """
    path.write_text(f"""<?xml version="1.0" encoding="UTF-8" ?>
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>udp_loopback_{peers}</transport_id>
      <type>UDPv4</type>
      <maxInitialPeersRange>{peers}</maxInitialPeersRange>
      <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="loopback_{peers}_peers" is_default_profile="true">
    <rtps>
      <userTransports><transport_id>udp_loopback_{peers}</transport_id></userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
    </rtps>
  </participant>
</profiles>
""")
    return path


def many_process_environment(env: dict[str, str], processes: int, folder: Path) -> dict[str, str]:
    """Return ``env`` with a :func:`loopback_peers_profile` when ``processes`` exceed :data:`LOCALHOST_PEERS`.

    Unchanged when the user set their own Fast DDS profile, or for fewer processes (the default transports).
    """
    if processes <= LOCALHOST_PEERS - 2 or "FASTRTPS_DEFAULT_PROFILES_FILE" in env:  # 2: room for the user's own
        return env
    profile = loopback_peers_profile(folder / "fastdds_loopback_peers.xml", processes + 8)
    return {**env, "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile)}


@dataclass
class GraphConfig:
    """What to run.

    Attributes
    ----------
    bag_path : path of the input bag (from ``cnn-fct mot2bag``)
    output_path : MOTChallenge result file the recorder writes
    params_file : ROS 2 params file passed to every node (optional)
    image_topic : camera topic in the bag
    frame_rate, start_time : of the bag's stamps (for the recorder's frame numbers)
    rate : playback speed
    node_parameters : extra ``name:=value`` per executable
    log_dir : where each process's output goes
    namespace : ROS namespace of the whole pipeline (``/cam0``; ``''``: the root). The player's topics
        (the bag's, ``/clock``) are remapped into it, so one bag can feed several namespaces.
    image_transport : ``auto`` (``raw`` if the bag has ``sensor_msgs/Image`` on ``image_topic``, else
        ``compressed`` if it has ``CompressedImage`` on ``image_topic/compressed``), ``raw`` or ``compressed``:
        what the image nodes subscribe (their ``image_transport`` parameter); see :func:`image_input`.
    """

    bag_path: Path
    output_path: Path
    params_file: Path | None = None
    image_topic: str = "/camera/image_raw"
    frame_rate: float = 25.0
    start_time: float = 1.0
    rate: float = 1.0
    node_parameters: dict[str, dict[str, str]] = field(default_factory=dict)
    log_dir: Path | None = None
    namespace: str = ""
    image_transport: str = "auto"

    def __post_init__(self) -> None:
        if self.image_transport not in ("auto", *IMAGE_TYPES):
            raise ValueError(f"GraphConfig.image_transport must be auto, raw or compressed, "
                             f"got {self.image_transport!r}")
        if self.namespace and not re.fullmatch(r"(/[A-Za-z][A-Za-z0-9_]*)+", self.namespace):
            raise ValueError(f"GraphConfig.namespace must be '' or /name (letters, digits, _), got {self.namespace!r}")
        if not self.image_topic.startswith("/"):
            raise ValueError(f"GraphConfig.image_topic must be an absolute topic name, got {self.image_topic!r}")


#: image_transport name -> the message type the image nodes subscribe with it
IMAGE_TYPES = {"raw": "sensor_msgs/msg/Image", "compressed": "sensor_msgs/msg/CompressedImage"}


def image_input(bag: Path, image_topic: str, transport: str = "auto") -> tuple[str, str]:
    """Return ``(transport, topic)`` of the camera images of ``bag``, as the image nodes will subscribe them.

    Raises
    ------
    GraphError
        The bag has no images there (or of another type): the message says what it has and what to pass, since
        nodes would otherwise wait for images that never come and track nothing.
    """
    from .bags import BagError, bag_topics, compressed_topic

    try:
        topics = bag_topics(bag)
    except BagError as error:
        raise GraphError(str(error)) from error
    candidates = {"raw": image_topic, "compressed": compressed_topic(image_topic)}
    wanted = list(IMAGE_TYPES) if transport == "auto" else [transport]
    for name in wanted:
        if topics.get(candidates[name]) == IMAGE_TYPES[name]:
            return name, candidates[name]
    expected = " or ".join(f"{candidates[name]} ({IMAGE_TYPES[name]})" for name in wanted)
    wrong = "".join(f"; {candidates[name]} is {topics[candidates[name]]}" for name in wanted
                    if candidates[name] in topics)
    images = [f"{topic} ({kind})" for topic, kind in topics.items() if kind in IMAGE_TYPES.values()]
    hint = " (pass --image-topic, and --image-transport for a compressed stream)" if images else ""
    raise GraphError(f"0 images to track in {bag}: expected {expected}{wrong}; the bag has "
                     f"{', '.join(images) if images else 'no image topic'}{hint}")


@dataclass(frozen=True)
class Placement:
    """Where each executable runs: a command prefix (e.g. ``ip netns exec NS``) and its environment.

    Attributes
    ----------
    prefixes : executable -> command prefix (missing: none)
    environments : executable -> environment (missing: the graph's)
    """

    prefixes: dict[str, tuple[str, ...]] = field(default_factory=dict)
    environments: dict[str, dict[str, str]] = field(default_factory=dict)


class Deployment(Protocol):
    """Where a graph run's processes run, when not all on this machine's loopback (the default).

    :func:`run_graphs` calls ``up`` once before any process starts, ``tick`` about five times a second while the
    graph runs (with the frames answered so far; where faults are injected), ``traffic`` once the processes have
    stopped, and ``down`` at the end whatever happens.
    """

    def up(self, env: dict[str, str]) -> Placement:
        """Make the place (e.g. network namespaces) and return where each executable runs in it."""

    def tick(self, answered: int) -> None:
        """Act while the graph runs (e.g. inject a fault), given the frames answered so far."""

    def traffic(self) -> dict:
        """Return what the run carried between its places (e.g. bytes per host link), for :class:`GraphRun`."""

    def down(self) -> None:
        """Remove what ``up`` made."""


def _command(executable: str, parameters: dict[str, str], remaps: dict[str, str],
             params_file: Path | None) -> list[str]:
    command = [sys.executable, "-m", NODES[executable], "--ros-args"]
    if params_file is not None:
        command += ["--params-file", str(params_file)]
    for name, value in parameters.items():
        command += ["-p", f"{name}:={value}"]
    for source, target in remaps.items():
        command += ["-r", f"{source}:={target}"]
    return command


def _latched(topic: str, side: str, depth: int = 300) -> dict[str, str]:
    """QoS overrides making one side of a frame link transient-local with a deep history.

    A node that matches its peer a moment after the first frames (discovery is pairwise, and
    no one process sees when the others have matched) then still receives them.
    """
    prefix = f"qos_overrides.{topic}.{side}"
    return {f"{prefix}.durability": "transient_local", f"{prefix}.history": "keep_last", f"{prefix}.depth": str(depth)}


def graph_commands(config: GraphConfig) -> dict[str, list[str]]:
    """Return the command line of every process, keyed by executable name."""
    # Reliable images on every hop of the replay; auto (unresolved) means raw, as run_graphs resolves it first.
    transport = "raw" if config.image_transport == "auto" else config.image_transport
    reliable = {"image_reliability": "reliable", "image_depth": "100", "image_transport": transport}
    namespace = config.namespace
    regions, detections, tracks = (f"{namespace}/segmentation_node/regions", f"{namespace}/detection_node/detections",
                                   f"{namespace}/tracker_node/tracks")
    links = {
        "segmentation_node": _latched(regions, "publisher"),
        # /mot/detections comes from the player, which offers volatile QoS and waits for its own matches; a deep
        # history all the same, or a burst while the node is busy (a loaded machine) overflows it.
        "detection_node": {**_latched(regions, "subscription"), **_latched(detections, "publisher"),
                           f"qos_overrides.{namespace}/mot/detections.subscription.history": "keep_last",
                           f"qos_overrides.{namespace}/mot/detections.subscription.depth": "300"},
        "tracker_node": {**_latched(detections, "subscription"), **_latched(tracks, "publisher")},
        "track_recorder": _latched(tracks, "subscription"),
    }
    extra = {name: {**links.get(name, {}), **values} for name, values in config.node_parameters.items()}
    # Only the regions backend subscribes to the regions: without it segmentation_node is not started (it would
    # take a core for nothing) and the player does not wait for a subscriber that never comes.
    segmenting = detection_backend(config) == "regions"
    wait_for = tuple(namespace + w for w in WAIT_FOR if segmenting or not w.startswith(WAIT_FOR[0]))
    for name, values in links.items():
        extra.setdefault(name, values)
    # Relative names, resolved in the pipeline's namespace; the player's recorded (absolute) topics and every
    # node's /clock are moved into it, so pipelines of one bag in two namespaces never meet.
    image = config.image_topic.lstrip("/")
    scoped = {"__ns": namespace, "/clock": "clock"} if namespace else {}
    player_remaps = {**scoped, **({topic: topic.lstrip("/") for topic in _bag_topic_names(config.bag_path)}
                                  if namespace else {})}
    commands = {
        "track_recorder": _command("track_recorder", {"output_path": str(config.output_path),
                                                      "frame_rate": str(config.frame_rate),
                                                      "start_time": str(config.start_time),
                                                      **extra.get("track_recorder", {})},
                                   {**scoped, "tracks": "tracker_node/tracks"}, config.params_file),
        "tracker_node": _command("tracker_node", {**reliable, **extra.get("tracker_node", {})},
                                 {**scoped, "detections": "detection_node/detections", "image": image},
                                 config.params_file),
        "detection_node": _command("detection_node", {**reliable, **extra.get("detection_node", {})},
                                   {**scoped, "regions": "segmentation_node/regions", "image": image,
                                    "detections_in": "mot/detections"},
                                   config.params_file),
        "segmentation_node": _command("segmentation_node", {**reliable, **extra.get("segmentation_node", {})},
                                      {**scoped, "image": image}, config.params_file),
        "bag_player": _command("bag_player", {"bag_path": str(config.bag_path), "rate": str(config.rate),
                                              "exit_when_done": "true", "wait_for_subscribers": "2",
                                              "qos_reliability": "reliable",  # a best-effort camera bag too
                                              "wait_for": ",".join(wait_for),
                                              **extra.get("bag_player", {})}, player_remaps, config.params_file),
    }
    if not segmenting:
        del commands["segmentation_node"]
    return commands


def detection_backend(config: GraphConfig) -> str:
    """Return the ``backend`` detection_node will run: its node parameter, else the params file's, else ``regions``."""
    given = config.node_parameters.get("detection_node", {}).get("backend")
    if given is None and config.params_file is not None:
        from .core import config_io

        try:
            given = config_io.load_yaml_parameters(config.params_file, "detection_node", config.namespace).get(
                "backend")
        except (OSError, ValueError):
            given = None  # the node reads the file itself and names what is wrong with it
    return str(given) if given is not None else "regions"


def _bag_topic_names(bag: Path) -> list[str]:
    """Return the topics of ``bag`` (none if it cannot be read: the player then names the problem)."""
    from .bags import BagError, bag_topics

    try:
        return sorted(bag_topics(bag))
    except BagError:
        return []


#: the player starts once every link of the chain has its subscriber (names inside the pipeline's namespace)
WAIT_FOR = ("/segmentation_node/regions=1", "/detection_node/detections=1", "/tracker_node/tracks=1")


class Graph:
    """Running processes of one graph; use as a context manager to be sure they stop.

    Parameters
    ----------
    config : what to run
    env : environment of the processes (:func:`ros_environment` if not given)
    placement : where each executable runs (default: here, with ``env``)
    """

    def __init__(self, config: GraphConfig, env: dict[str, str] | None = None,
                 placement: Placement | None = None) -> None:
        self.config = config
        self.env = env or ros_environment()
        self.placement = placement or Placement()
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs = []
        self.commands = graph_commands(config)  # once: it reads the bag's topics and the params file

    def start(self, settle_seconds: float = 2.0) -> None:
        """Start every node but the player, give discovery a moment, then start the player."""
        self.start_nodes()
        time.sleep(settle_seconds)
        self.start_player()

    def start_nodes(self) -> None:
        """Start every process but the player."""
        for name in self.commands:
            if name != "bag_player":
                self._spawn(name, f"{name}.log")

    def start_player(self) -> None:
        """Start the player (it waits until the graph is connected, then plays)."""
        self._spawn("bag_player", "bag_player.log")

    def _spawn(self, name: str, log_name: str) -> None:
        log_dir = self.config.log_dir
        if log_dir is not None:
            Path(log_dir).mkdir(parents=True, exist_ok=True)
        stream = open(Path(log_dir) / log_name, "w") if log_dir else subprocess.DEVNULL
        if log_dir:
            self._logs.append(stream)
        command = [*self.placement.prefixes.get(name, ()), *self.commands[name]]
        self.processes[name] = subprocess.Popen(command, env=self.placement.environments.get(name, self.env),
                                                stdout=stream, stderr=subprocess.STDOUT)

    def restart(self, name: str) -> None:
        """Kill one process (SIGKILL, as a crash would) and start it again with the same command."""
        process = self.processes[name]
        process.kill()
        process.wait()
        self._spawn(name, f"{name}.restarted.log")

    def wait_for_player(self, timeout: float) -> int | None:
        """Wait until the player has published everything and exited; returns its exit code.

        Returns early, with None, when another process fails first (nothing could be answered any more)
        or the player is not done after ``timeout`` seconds.
        """
        player, deadline = self.processes["bag_player"], time.monotonic() + timeout
        while True:  # polled at least once: a player already done counts even with no time left
            code = player.poll()
            if code is not None:
                return code
            if any(name != "bag_player" for name in self.failed()) or time.monotonic() >= deadline:
                return None
            time.sleep(0.1)

    def failed(self) -> dict[str, int]:
        """Return the processes that already exited with an error code."""
        return {n: p.returncode for n, p in self.processes.items() if p.poll() not in (None, 0)}

    def stop(self, timeout: float = 20.0) -> dict[str, int]:
        """SIGINT every process, wait, kill what hangs; returns the exit codes."""
        for process in self.processes.values():
            if process.poll() is None:
                process.send_signal(signal.SIGINT)
        codes = {}
        for name, process in self.processes.items():
            try:
                codes[name] = process.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                process.kill()
                codes[name] = process.wait()
                LOGGER.warning("%s did not stop on SIGINT and was killed", name)
        for stream in self._logs:
            stream.close()
        return codes

    def __enter__(self) -> "Graph":
        self.start()
        return self

    def __exit__(self, *exc) -> None:
        self.stop()


@dataclass(frozen=True)
class GraphRun:
    """A graph run that answered every frame of its bag.

    Attributes
    ----------
    output_path : the result file, written (renamed into place) only now
    frames : frames of the bag, every one answered
    seconds : wall time of the run
    exit_codes : of every process (all 0)
    link_bytes : on a run with a :class:`Deployment`, what its ``traffic()`` returned (e.g. bytes per host link,
        the same for every camera of the run); empty on this machine
    """

    output_path: Path
    frames: int
    seconds: float
    exit_codes: dict[str, int]
    link_bytes: dict = field(default_factory=dict)


def header_stamp_ns(cdr: bytes) -> int:
    """Return the header stamp of a serialised message whose first field is a ``std_msgs/Header`` (raw CDR)."""
    order = "<" if cdr[1] & 1 else ">"  # the encapsulation kind: CDR_LE is 0x0001, CDR_BE 0x0000
    seconds, nanoseconds = struct.unpack_from(f"{order}iI", cdr, 4)
    return seconds * 1_000_000_000 + nanoseconds


def bag_frame_stamps(bag: Path, topic: str) -> list[int]:
    """Return the distinct header stamps of ``topic`` in ``bag``, in order: the frames a graph run must answer."""
    from .bags import read_bag

    return sorted({header_stamp_ns(message.data) for message in read_bag(bag, [topic])})


def check_destination(path: Path) -> None:
    """Refuse an output path that cannot be written: a folder, a parent that is missing, not a folder or read-only."""
    path = Path(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise GraphError(f"--out {path} is a folder; give a file name")
    if not parent.is_dir():
        raise GraphError(f"--out {path}: its folder {parent} does not exist or is not a folder")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise GraphError(f"--out {path}: its folder {parent} is not writable")


def _last_error(log: Path) -> str:
    """Return the last error line of a node's log ('' if none)."""
    try:
        lines = log.read_text(errors="replace").splitlines()
    except OSError:
        return ""
    # The first error is the cause (a configure that failed); what follows it is the consequence.
    errors = [line.strip() for line in lines if "[ERROR]" in line] or \
        [line.strip() for line in lines if "[FATAL]" in line or "Error" in line]
    return re.sub(r"^\[\w+\] \[[\d.]+\] \[[^\]]*\]: ", "", errors[0])[-300:] if errors else ""


def _recorded_stamps(report: Path) -> set[int]:
    try:
        return {int(frame[0]) for frame in json.loads(report.read_text())["frames"]}
    except (OSError, ValueError, KeyError, TypeError, IndexError):
        return set()


def run_graph(config: GraphConfig, env: dict[str, str] | None = None, timeout: float = 600.0,
              drain: float = 10.0, deployment: Deployment | None = None) -> GraphRun:
    """Play ``config.bag_path`` through the graph and write ``config.output_path`` only if every frame was answered.

    The recorder writes into a private temporary folder beside the output; the result is renamed into
    place (keeping the mode of a file it replaces) only when the recorder holds tracks for every image
    stamp of the bag and every process exited cleanly. Otherwise, and on any exit (an exception,
    Ctrl-C, SIGTERM turned into ``SystemExit``), the temporary folder is removed and an existing output
    is left as it was: a partial result never looks like a complete one.

    Parameters
    ----------
    config : what to run; ``output_path`` is the final result file
    env : environment of the processes (:func:`ros_environment` if not given)
    timeout : seconds the player may take
    drain : seconds, at most, to wait after the player for the last frames to be recorded
    deployment : where the processes run (see :func:`run_graphs`); None: here, on loopback

    Raises
    ------
    GraphError
        Naming the frames that were not answered, the processes that failed and their last error line.
    """
    return run_graphs([config], env, timeout, drain, deployment=deployment)[0]


@dataclass
class _Pipeline:
    """One camera's pipeline during a run: its graph, what it must answer, where its files go."""

    config: GraphConfig
    expected: list[int]
    work: Path | None = None
    graph: Graph | None = None

    @property
    def report(self) -> Path:
        return self.work / "recorder_report.json"

    @property
    def partial(self) -> Path:
        return self.work / Path(self.config.output_path).name

    @property
    def log_dir(self) -> Path:
        return Path(self.config.log_dir) if self.config.log_dir is not None else self.work / "logs"

    def start_graph(self, env: dict[str, str], placement: Placement | None) -> Graph:
        """Make the graph of this pipeline, writing into its private folder (nothing started yet)."""
        parameters = {name: dict(values) for name, values in self.config.node_parameters.items()}
        parameters.setdefault("track_recorder", {}).update(report_path=str(self.report))
        parameters["track_recorder"].setdefault("flush_period", "0.5")
        for name in ("detection_node", "tracker_node"):  # a node that cannot configure ends the run at once
            parameters.setdefault(name, {}).setdefault("exit_on_configure_failure", "true")
        run_config = GraphConfig(**{**self.config.__dict__, "output_path": self.partial,
                                    "node_parameters": parameters, "log_dir": self.log_dir})
        self.graph = Graph(run_config, env, placement)
        return self.graph

    def answered(self) -> int:
        """Return how many of the expected frames the recorder holds so far."""
        return len(_recorded_stamps(self.report) & set(self.expected))

    def problems(self, player_code: int | None, failed: dict[str, int], codes: dict[str, int],
                 unfinished: str) -> list[str]:
        """Return what went wrong (empty: every frame answered, every process fine).

        ``unfinished`` says why the player may not have finished (the timeout, or another pipeline's failure).
        """
        recorded = _recorded_stamps(self.report)
        missing = [stamp for stamp in self.expected if stamp not in recorded]
        problems = []
        if player_code is None and not failed:
            problems.append(unfinished)
        stopped_badly = {n: c for n, c in codes.items() if c != 0}
        if not failed and not missing and "track_recorder" not in stopped_badly:
            # Every frame is recorded and the recorder closed its file: a node that was slow to stop
            # afterwards (killed on a loaded machine) changed nothing in the result.
            for name, code in stopped_badly.items():
                LOGGER.warning("%s exited with code %s after the run was complete; the result stands", name, code)
            stopped_badly = {}
        for name, code in (failed or stopped_badly).items():
            last = _last_error(self.log_dir / f"{name}.log")
            problems.append(f"{name} exited with code {code}" + (f": {last}" if last else ""))
        if missing:
            first = ", ".join(f"{stamp / 1e9:.3f}" for stamp in missing[:5])
            problems.insert(0, f"no tracks for {len(missing)} of {len(self.expected)} frames (stamps {first}"
                               f"{', ...' if len(missing) > 5 else ''} s)")
        return problems


def run_graphs(configs: Sequence[GraphConfig], env: dict[str, str] | None = None, timeout: float = 600.0,
               drain: float = 10.0, deployment: Deployment | None = None,
               show_progress: bool = False) -> list[GraphRun]:
    """Run several pipelines at once (one per camera, each in its own ROS namespace) and write every result or none.

    Each pipeline behaves as in :func:`run_graph`; the results are renamed into place only when every
    pipeline answered every frame of its bag. With a ``deployment``, the processes run where it places them
    (every pipeline the same way) and what it made is removed at the end whatever happens.

    Parameters
    ----------
    configs : one per pipeline, with distinct ``namespace`` and ``output_path`` when more than one
    env, timeout, drain : as in :func:`run_graph` (``timeout`` is for all the players together)
    deployment : where the processes run (:class:`Deployment`), or None to run here on loopback
    show_progress : draw a bar of the frames answered (on a terminal only)

    Raises
    ------
    GraphError
        Naming, per pipeline, the frames not answered and the processes that failed; nothing is written then.
    """
    from .progress import progress

    configs = list(configs)
    if not configs:
        raise GraphError("no pipeline to run")
    outputs = [Path(c.output_path) for c in configs]
    for what, values in (("--out", [str(o.resolve()) for o in outputs]), ("namespace", [c.namespace for c in configs])):
        if len(configs) > 1 and len(set(values)) < len(values):
            raise GraphError(f"{len(configs)} pipelines need distinct {what} values, got {', '.join(values)}")
    for output in outputs:
        check_destination(output)
    pipelines = []
    for config in configs:
        transport, topic = image_input(Path(config.bag_path), config.image_topic, config.image_transport)
        config = dataclasses.replace(config, image_transport=transport)
        expected = bag_frame_stamps(Path(config.bag_path), topic)
        if not expected:
            raise GraphError(f"{config.bag_path} has no messages on {topic}: nothing to track")
        pipelines.append(_Pipeline(config, expected))
    env = env or ros_environment()
    deployed, profiles = False, Path(tempfile.mkdtemp(prefix="cnn-fct-dds-"))
    started = time.monotonic()
    try:
        placement = None
        if deployment is None:  # elsewhere each place is a machine of its own, with few processes
            env = many_process_environment(env, sum(len(graph_commands(p.config)) for p in pipelines), profiles)
        else:
            deployed = True
            placement = deployment.up(env)
        for pipeline, output in zip(pipelines, outputs):
            pipeline.work = Path(tempfile.mkdtemp(prefix=f".{output.name}.", suffix=".partial",
                                                  dir=output.parent or "."))
            pipeline.start_graph(env, placement)
        player_codes, failed, timed_out = [None] * len(pipelines), [{} for _ in pipelines], False
        total = sum(len(p.expected) for p in pipelines)
        try:
            for pipeline in pipelines:
                pipeline.graph.start_nodes()
            time.sleep(2.0)  # discovery's moment, once for all pipelines
            for pipeline in pipelines:
                pipeline.graph.start_player()
            with progress(total, "frames answered", enabled=show_progress) as bar:
                deadline = time.monotonic() + timeout
                while True:  # until every player is done, a node fails, or the time is up
                    player_codes = [p.graph.processes["bag_player"].poll() for p in pipelines]
                    answered = sum(p.answered() for p in pipelines)
                    bar.update_to(answered)
                    if deployment is not None:
                        deployment.tick(answered)
                    if all(code is not None for code in player_codes) or time.monotonic() >= deadline or \
                            any(name != "bag_player" for p in pipelines for name in p.graph.failed()):
                        break
                    time.sleep(0.2)
                timed_out = time.monotonic() >= deadline
                deadline = time.monotonic() + drain
                while all(code == 0 for code in player_codes) and time.monotonic() < deadline \
                        and not any(p.graph.failed() for p in pipelines):
                    answered = sum(p.answered() for p in pipelines)
                    bar.update_to(answered)
                    if deployment is not None:
                        deployment.tick(answered)
                    if answered >= total:
                        break
                    time.sleep(0.2)
            failed = [p.graph.failed() for p in pipelines]  # what failed by itself, before being stopped
        finally:
            codes = [p.graph.stop() for p in pipelines]
        link_bytes = deployment.traffic() if deployment is not None else {}
        unfinished = f"bag_player did not finish within {timeout:g} s" if timed_out else \
            "stopped unfinished because another pipeline failed"
        messages = []
        for pipeline, code, failures, stopped in zip(pipelines, player_codes, failed, codes):
            problems = pipeline.problems(code, failures, stopped, unfinished)
            if problems:
                label = f"{pipeline.config.bag_path}" + (f" as {pipeline.config.namespace}"
                                                         if pipeline.config.namespace else "")
                messages.append(f"graph run on {label} failed: {'; '.join(problems)} (logs in {pipeline.log_dir})")
        if messages:
            written = f"{outputs[0]} was not written" if len(outputs) == 1 else \
                f"none of the {len(outputs)} results was written"
            raise GraphError(f"{'; '.join(messages)}; {written}")
        seconds = round(time.monotonic() - started, 1)
        runs = []
        for pipeline, output, stopped in zip(pipelines, outputs, codes):
            mode = stat.S_IMODE(output.stat().st_mode) if output.is_file() else 0o666 & ~_umask()
            os.chmod(pipeline.partial, mode)
            os.replace(pipeline.partial, output)
            runs.append(GraphRun(output, len(pipeline.expected), seconds, stopped, link_bytes))
        return runs
    finally:
        for pipeline in pipelines:
            if pipeline.work is not None:
                shutil.rmtree(pipeline.work, ignore_errors=True)
        if deployed:
            deployment.down()
        shutil.rmtree(profiles, ignore_errors=True)


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def claim_output_dir(path: Path, command: str) -> Path:
    """Make ``path`` the output folder of ``cnn-fct COMMAND``, refusing a non-empty folder it did not write.

    The command leaves a marker file ``.cnn-fct-COMMAND`` in the folder; a later run of the same command
    may then replace what is in it (its own earlier outputs). A folder that is not empty and has no marker
    is someone else's: refused, nothing in it touched.

    Raises
    ------
    ValueError
        Naming the folder and why (not a folder, or not empty without the marker).
    """
    path = Path(path)
    marker = path / f".cnn-fct-{command}"
    if path.is_symlink() or (path.exists() and not path.is_dir()):
        raise ValueError(f"--out-dir {path}: exists and is not a folder")
    if path.is_dir() and any(path.iterdir()) and not marker.is_file():
        raise ValueError(f"--out-dir {path}: folder is not empty and was not written by cnn-fct {command} "
                         f"(no {marker.name} in it); nothing was changed, choose an empty or new folder")
    path.mkdir(parents=True, exist_ok=True)
    if not marker.is_file():
        marker.write_text(f"written by cnn-fct {command}; a later run of it may replace this folder's contents\n")
    return path


def remove_earlier_output(path: Path, folder: Path, command: str) -> None:
    """Delete ``path``, an earlier output of ``command`` inside its claimed ``folder`` (see :func:`claim_output_dir`).

    Only a path inside a folder that carries the command's marker is ever deleted, and never through a symlink.
    """
    path, folder = Path(path), Path(folder)
    if not (folder / f".cnn-fct-{command}").is_file() or path.parent.resolve() != folder.resolve():
        raise ValueError(f"{path}: not an output of cnn-fct {command} in {folder}; not deleting it")
    if path.is_symlink() or path.is_file():
        path.unlink()
    elif path.is_dir():
        shutil.rmtree(path)


def latency_summary(player_log: Path, tracker_report: Path, image_topic: str) -> dict:
    """Median and p95 of frame-in (player publishes the image) to tracks-published latency, in ms."""
    published = {int(k): v for k, v in json.loads(player_log.read_text()).get(image_topic, {}).items()}
    report = json.loads(tracker_report.read_text())
    latencies = [(wall - published[stamp]) / 1e6 for stamp, wall, _ in report["frames"] if stamp in published]
    processing = [ms for _, _, ms in report["frames"]]
    if not latencies:
        raise ValueError(f"no frame of {tracker_report} matches a published image in {player_log}")
    return {"frames_published": len(published), "tracks_messages": len(report["frames"]),
            "latency_ms_median": round(float(np.median(latencies)), 2),
            "latency_ms_p95": round(float(np.percentile(latencies, 95)), 2),
            "tracker_processing_ms_median": round(float(np.median(processing)), 3),
            "tracker_processing_ms_p95": round(float(np.percentile(processing, 95)), 3),
            "counters": report["counters"]}

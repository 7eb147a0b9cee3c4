# SPDX-License-Identifier: Apache-2.0
"""The processes of one node graph: what each runs, where, and the :class:`Graph` that starts and stops them.

:func:`graph_commands` gives each process's command line, :class:`Placement` where it runs.

bag_player -> segmentation_node -> detection_node -> tracker_node -> track_recorder, each a
separate process with the same params file, topics remapped to one another, stopped cleanly
with SIGINT (each node's main() then destroys the node and shuts rclpy down); with ``GraphConfig.one_process``
the three middle nodes are one ``pipeline_process``. Replays answer every frame: detection_node and tracker_node
get ``drop_when_busy:=false`` unless ``GraphConfig.live``. :mod:`.graph` runs a graph on a bag and checks every
frame was answered.
"""

from __future__ import annotations

import logging
import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from .dds import ros_environment

LOGGER = logging.getLogger(__name__)

#: executable -> Python module (the console scripts in setup.py run the same mains)
NODES = {
    "bag_player": "cnn_fct_tracker.nodes.bag_player",
    "segmentation_node": "cnn_fct_tracker.nodes.segmentation_node",
    "detection_node": "cnn_fct_tracker.nodes.detection_node",
    "tracker_node": "cnn_fct_tracker.nodes.tracker_node",
    "track_recorder": "cnn_fct_tracker.nodes.track_recorder",
    "pipeline_process": "cnn_fct_tracker.nodes.pipeline_process",
}
#: Where a command's ``auto`` placement runs the three stages (``pipeline.launch.py``'s ``one_process:=auto``, ``cnn-fct
#: demo``): one process on at most this many cores. On 2 cores it met 30 FPS at p95 <= 66 ms three runs in a row in 3
#: of 4 series, separate processes in none, and its live mode holds a frame while the tracker is busy when that pays
#: (docs/realtime.md). More cores keep a process per node (not measured here: a node's crash stays its own).
AUTO_ONE_PROCESS_CORES = 2
#: The placements a command offers: ``auto`` (:func:`one_process_for`), ``one`` process, or a process per node.
PLACEMENTS = ("auto", "one", "separate")


def available_cores() -> int:
    """Return the cores this process may run on (its affinity, as a container sets it), else the machine's."""
    try:
        return len(os.sched_getaffinity(0))
    except (AttributeError, OSError):
        return os.cpu_count() or 1


def one_process_for(placement: str, cores: int | None = None) -> bool:
    """Tell whether ``placement`` (one of :data:`PLACEMENTS`) runs the stages in one process on ``cores`` cores.

    ``cores`` defaults to :func:`available_cores`; ``auto`` is one process on at most :data:`AUTO_ONE_PROCESS_CORES`.
    """
    if placement not in PLACEMENTS:
        raise ValueError(f"placement must be one of {', '.join(PLACEMENTS)}, got {placement!r}")
    if placement == "auto":
        return (available_cores() if cores is None else cores) <= AUTO_ONE_PROCESS_CORES
    return placement == "one"


#: The nodes ``pipeline_process`` runs in one process (with ``GraphConfig.one_process``).
PIPELINE_NODES = ("segmentation_node", "detection_node", "tracker_node")


class GraphError(ValueError):
    """A graph run that did not answer every frame (or could not run); the text says what was missing and why."""


#: A scoring replay's images in flight before the player waits (GraphConfig.max_unanswered): below the tracker's
#: pairing cache (30 images waiting for their detections) and the image QoS depth (100), so none falls out of either.
SCORING_MAX_UNANSWERED = 20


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
    one_process : run segmentation_node, detection_node and tracker_node as one ``pipeline_process`` (in-memory
        hand-off between the stages) instead of a process each; the same topics and results.
    live : ``drop_when_busy:=true`` on detection_node and tracker_node (the newest frame wins, drops counted), as
        for a camera; false (the default, a replay meant for scoring): ``drop_when_busy:=false``, every frame
        answered. A ``drop_when_busy`` in ``node_parameters`` wins over both.
    max_unanswered : a replay for scoring (not ``live``) holds its next image while this many are unanswered by
        the tracks topic (bag_player's ``answer_topic``), so a graph slower than the bag's rate is never
        overrun (its queues would drop frames); the holds are in the player's log. 0: never hold.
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
    one_process: bool = False
    live: bool = False
    max_unanswered: int = SCORING_MAX_UNANSWERED

    def __post_init__(self) -> None:
        if isinstance(self.max_unanswered, bool) or not isinstance(self.max_unanswered, int) \
                or self.max_unanswered < 0:
            raise ValueError(f"GraphConfig.max_unanswered must be an integer >= 0, got {self.max_unanswered!r}")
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


def _pipeline_command(parameters: dict[str, dict[str, str]], remaps: dict[str, str],
                      params_file: Path | None) -> list[str]:
    """Return ``pipeline_process``'s command line: each node's parameters as ``-p NODE:NAME:=VALUE``."""
    command = _command("pipeline_process", {}, remaps, params_file)
    for node, values in parameters.items():
        for name, value in values.items():
            command += ["-p", f"{node}:{name}:={value}"]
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
    # Scoring replays answer every frame; a live run drops what comes while busy (newest frame wins, counted).
    dropping = {"drop_when_busy": "true" if config.live else "false"}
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
    backend = detection_backend(config)
    segmenting = backend == "regions"
    # The busiest topic's subscribers: the images go to the tracker and to the detector or the segmentation; with
    # the public backend only the tracker takes them (detection_node relays the bag's detections), so waiting for a
    # second would hold the player for the full 30 s.
    busiest = "1" if backend == "public" else "2"
    wait_for = tuple(namespace + w for w in WAIT_FOR if segmenting or not w.startswith(WAIT_FOR[0]))
    if config.one_process:  # regions and detections are handed over in the process: only the recorder subscribes
        busiest, wait_for = "1", (namespace + WAIT_FOR[-1],)
    for name, values in links.items():
        extra.setdefault(name, values)
    # Relative names, resolved in the pipeline's namespace; the player's recorded (absolute) topics and every
    # node's /clock are moved into it, so pipelines of one bag in two namespaces never meet.
    image = config.image_topic.lstrip("/")
    scoped = {"__ns": namespace, "/clock": "clock"} if namespace else {}
    player_remaps = {**scoped, **({topic: topic.lstrip("/") for topic in _bag_topic_names(config.bag_path)}
                                  if namespace else {})}
    # The three stages' parameters and remaps, whether each runs in a process of its own or all in one.
    stages = {"tracker_node": ({**reliable, **dropping, **extra.get("tracker_node", {})},
                               {"detections": "detection_node/detections", "image": image}),
              "detection_node": ({**reliable, **dropping, **extra.get("detection_node", {})},
                                 {"regions": "segmentation_node/regions", "image": image,
                                  "detections_in": "mot/detections"}),
              "segmentation_node": ({**reliable, **extra.get("segmentation_node", {})}, {"image": image})}
    if not segmenting:
        del stages["segmentation_node"]
    commands = {"track_recorder": _command("track_recorder", {"output_path": str(config.output_path),
                                                              "frame_rate": str(config.frame_rate),
                                                              "start_time": str(config.start_time),
                                                              **extra.get("track_recorder", {})},
                                           {**scoped, "tracks": "tracker_node/tracks"}, config.params_file)}
    if not config.one_process:
        for name, (values, stage_remaps) in stages.items():
            commands[name] = _command(name, values, {**scoped, **stage_remaps}, config.params_file)
    from .bags import compressed_topic

    # A scoring replay waits for the graph when it is behind, instead of overrunning its queues.
    pacing = {} if config.live or not config.max_unanswered else {
        "answer_topic": "tracker_node/tracks", "max_unanswered": str(config.max_unanswered),
        "frame_topic": config.image_topic if transport == "raw" else compressed_topic(config.image_topic)}
    commands["bag_player"] = _command("bag_player", {"bag_path": str(config.bag_path), "rate": str(config.rate),
                                                     **pacing,
                                                     "exit_when_done": "true", "wait_for_subscribers": busiest,
                                                     "qos_reliability": "reliable",  # a best-effort camera bag too
                                                     "wait_for": ",".join(wait_for),
                                                     **extra.get("bag_player", {})}, player_remaps, config.params_file)
    if config.one_process:
        remaps = {**scoped, "image": image, "regions": "segmentation_node/regions",
                  "detections": "detection_node/detections", "detections_in": "mot/detections"}
        commands["pipeline_process"] = _pipeline_command(
            {name: stages[name][0] for name in PIPELINE_NODES if name in stages}, remaps, config.params_file)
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

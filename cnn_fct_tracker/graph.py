# SPDX-License-Identifier: Apache-2.0
"""Start the node graph as processes (what launch/pipeline.launch.py does, for installs without ros2launch).

bag_player -> segmentation_node -> detection_node -> tracker_node -> track_recorder, each a
separate process with the same params file, topics remapped to one another, stopped cleanly
with SIGINT (each node's main() then destroys the node and shuts rclpy down).
"""

from __future__ import annotations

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
from dataclasses import dataclass, field
from pathlib import Path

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
    reliable = {"image_reliability": "reliable", "image_depth": "100"}
    regions, detections, tracks = "/segmentation_node/regions", "/detection_node/detections", "/tracker_node/tracks"
    links = {
        "segmentation_node": _latched(regions, "publisher"),
        # /mot/detections comes from the player, which offers volatile QoS and waits for its own matches; a deep
        # history all the same, or a burst while the node is busy (a loaded machine) overflows it.
        "detection_node": {**_latched(regions, "subscription"), **_latched(detections, "publisher"),
                           "qos_overrides./mot/detections.subscription.history": "keep_last",
                           "qos_overrides./mot/detections.subscription.depth": "300"},
        "tracker_node": {**_latched(detections, "subscription"), **_latched(tracks, "publisher")},
        "track_recorder": _latched(tracks, "subscription"),
    }
    extra = {name: {**links.get(name, {}), **values} for name, values in config.node_parameters.items()}
    # Only the regions backend subscribes to the regions: waiting for a subscriber that never comes
    # would hold the player for its whole 30 s timeout.
    backend = config.node_parameters.get("detection_node", {}).get("backend", "regions")
    wait_for = WAIT_FOR if backend == "regions" else tuple(w for w in WAIT_FOR if not w.startswith(regions))
    for name, values in links.items():
        extra.setdefault(name, values)
    return {
        "track_recorder": _command("track_recorder", {"output_path": str(config.output_path),
                                                      "frame_rate": str(config.frame_rate),
                                                      "start_time": str(config.start_time),
                                                      **extra.get("track_recorder", {})},
                                   {"tracks": "/tracker_node/tracks"}, config.params_file),
        "tracker_node": _command("tracker_node", {**reliable, **extra.get("tracker_node", {})},
                                 {"detections": "/detection_node/detections", "image": config.image_topic},
                                 config.params_file),
        "detection_node": _command("detection_node", {**reliable, **extra.get("detection_node", {})},
                                   {"regions": "/segmentation_node/regions", "image": config.image_topic,
                                    "detections_in": "/mot/detections"},
                                   config.params_file),
        "segmentation_node": _command("segmentation_node", {**reliable, **extra.get("segmentation_node", {})},
                                      {"image": config.image_topic}, config.params_file),
        "bag_player": _command("bag_player", {"bag_path": str(config.bag_path), "rate": str(config.rate),
                                              "exit_when_done": "true", "wait_for_subscribers": "2",
                                              "wait_for": ",".join(wait_for),
                                              **extra.get("bag_player", {})}, {}, config.params_file),
    }


#: the player starts once every link of the chain has its subscriber
WAIT_FOR = ("/segmentation_node/regions=1", "/detection_node/detections=1", "/tracker_node/tracks=1")


class Graph:
    """Running processes of one graph; use as a context manager to be sure they stop."""

    def __init__(self, config: GraphConfig, env: dict[str, str] | None = None) -> None:
        self.config = config
        self.env = env or ros_environment()
        self.processes: dict[str, subprocess.Popen] = {}
        self._logs = []

    def start(self, settle_seconds: float = 2.0) -> None:
        """Start every node but the player, give discovery a moment, then start the player."""
        commands = graph_commands(self.config)
        log_dir = self.config.log_dir
        if log_dir is not None:
            Path(log_dir).mkdir(parents=True, exist_ok=True)
        for name, command in commands.items():
            if name == "bag_player":
                time.sleep(settle_seconds)
            stream = open(Path(log_dir) / f"{name}.log", "w") if log_dir else subprocess.DEVNULL
            if log_dir:
                self._logs.append(stream)
            self.processes[name] = subprocess.Popen(command, env=self.env, stdout=stream, stderr=subprocess.STDOUT)

    def restart(self, name: str) -> None:
        """Kill one process (SIGKILL, as a crash would) and start it again with the same command."""
        process = self.processes[name]
        process.kill()
        process.wait()
        log_dir = self.config.log_dir
        stream = open(Path(log_dir) / f"{name}.restarted.log", "w") if log_dir else subprocess.DEVNULL
        if log_dir:
            self._logs.append(stream)
        self.processes[name] = subprocess.Popen(graph_commands(self.config)[name], env=self.env, stdout=stream,
                                                stderr=subprocess.STDOUT)

    def wait_for_player(self, timeout: float) -> int | None:
        """Wait until the player has published everything and exited; returns its exit code.

        Returns early, with None, when another process fails first (nothing could be answered any more)
        or the player is not done after ``timeout`` seconds.
        """
        player, deadline = self.processes["bag_player"], time.monotonic() + timeout
        while time.monotonic() < deadline:
            code = player.poll()
            if code is not None:
                return code
            if any(name != "bag_player" for name in self.failed()):
                return None
            time.sleep(0.1)
        return None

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
    """

    output_path: Path
    frames: int
    seconds: float
    exit_codes: dict[str, int]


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
              drain: float = 10.0) -> GraphRun:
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

    Raises
    ------
    GraphError
        Naming the frames that were not answered, the processes that failed and their last error line.
    """
    output = Path(config.output_path)
    check_destination(output)
    expected = bag_frame_stamps(Path(config.bag_path), config.image_topic)
    if not expected:
        raise GraphError(f"{config.bag_path} has no messages on {config.image_topic}: nothing to track")
    work = Path(tempfile.mkdtemp(prefix=f".{output.name}.", suffix=".partial", dir=output.parent or "."))
    started = time.monotonic()
    try:
        partial, report = work / output.name, work / "recorder_report.json"
        parameters = {name: dict(values) for name, values in config.node_parameters.items()}
        parameters.setdefault("track_recorder", {}).update(report_path=str(report))
        parameters["track_recorder"].setdefault("flush_period", "0.5")
        for name in ("detection_node", "tracker_node"):  # a node that cannot configure ends the run at once
            parameters.setdefault(name, {}).setdefault("exit_on_configure_failure", "true")
        log_dir = Path(config.log_dir) if config.log_dir is not None else work / "logs"
        run_config = GraphConfig(**{**config.__dict__, "output_path": partial, "node_parameters": parameters,
                                    "log_dir": log_dir})
        graph = Graph(run_config, env)
        player_code, failed = None, {}
        try:
            graph.start()
            player_code = graph.wait_for_player(timeout)
            deadline = time.monotonic() + drain
            while player_code == 0 and time.monotonic() < deadline and not graph.failed():
                if len(_recorded_stamps(report)) >= len(expected):
                    break
                time.sleep(0.2)
            failed = graph.failed()  # what failed by itself, before being stopped
        finally:
            codes = graph.stop()
        recorded = _recorded_stamps(report)
        missing = [stamp for stamp in expected if stamp not in recorded]
        problems = []
        if player_code is None and not failed:
            problems.append(f"bag_player did not finish within {timeout:g} s")
        stopped_badly = {n: c for n, c in codes.items() if c != 0}
        if not failed and not missing and "track_recorder" not in stopped_badly:
            # Every frame is recorded and the recorder closed its file: a node that was slow to stop
            # afterwards (killed on a loaded machine) changed nothing in the result.
            for name, code in stopped_badly.items():
                LOGGER.warning("%s exited with code %s after the run was complete; the result stands", name, code)
            stopped_badly = {}
        for name, code in (failed or stopped_badly).items():
            last = _last_error(log_dir / f"{name}.log")
            problems.append(f"{name} exited with code {code}" + (f": {last}" if last else ""))
        if missing:
            first = ", ".join(f"{stamp / 1e9:.3f}" for stamp in missing[:5])
            problems.insert(0, f"no tracks for {len(missing)} of {len(expected)} frames (stamps {first}"
                               f"{', ...' if len(missing) > 5 else ''} s)")
        if problems:
            raise GraphError(f"graph run on {config.bag_path} failed: {'; '.join(problems)} (logs in {log_dir}); "
                             f"{output} was not written")
        mode = stat.S_IMODE(output.stat().st_mode) if output.is_file() else 0o666 & ~_umask()
        os.chmod(partial, mode)
        os.replace(partial, output)
        return GraphRun(output, len(expected), round(time.monotonic() - started, 1), codes)
    finally:
        shutil.rmtree(work, ignore_errors=True)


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

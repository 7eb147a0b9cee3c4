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
import signal
import subprocess
import sys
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


def ros_environment(domain_id: int | None = None) -> dict[str, str]:
    """Return this process's environment with DDS confined to loopback (and a domain, when given)."""
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    if domain_id is not None:
        env["ROS_DOMAIN_ID"] = str(domain_id)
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
        # /mot/detections comes from the player, which offers volatile QoS and waits for its own matches.
        "detection_node": {**_latched(regions, "subscription"), **_latched(detections, "publisher")},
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

    def wait_for_player(self, timeout: float) -> int:
        """Wait until the player has published everything and exited; returns its exit code."""
        return self.processes["bag_player"].wait(timeout=timeout)

    def failed(self) -> dict[str, int]:
        """Return the processes that already exited with an error code."""
        return {n: p.returncode for n, p in self.processes.items() if p.poll() not in (None, 0)}

    def stop(self, timeout: float = 10.0) -> dict[str, int]:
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

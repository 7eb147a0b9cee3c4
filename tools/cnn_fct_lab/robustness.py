# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab robustness``: faults injected into a bag and played through the live node graph.

Then a core soak. Writes a report of the cases tried, which were survived, frames in vs out, and
memory and latency over time.

A fault bag is a synthetic sequence written by :func:`~cnn_fct_tracker.bags.mot2bag` and then
rewritten message by message (:func:`inject_faults`): a corrupt image, a frame whose stamp
repeats the previous one, dropped frames, a detection with NaN coordinates, and a change of
resolution part way. The graph must answer every detection message with one tracks message,
keep every process alive, and count each fault in the tracker's diagnostics.
"""

from __future__ import annotations

import json
import logging
import os
import platform
import shutil
import tempfile
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from cnn_fct_tracker.bags import (
    DETECTIONS_TOPIC,
    GROUND_TRUTH_TOPIC,
    IMAGE_TOPIC,
    BagOptions,
    detection_array,
    mot2bag,
    read_bag,
    typestore,
)
from cnn_fct_tracker.core.data.mot import atomic_write_text
from cnn_fct_tracker.progress import progress

LOGGER = logging.getLogger(__name__)


@dataclass(frozen=True)
class FaultPlan:
    """Which frames (1-based, of the original sequence) get which fault.

    Attributes
    ----------
    corrupt_image_frame : int
        The image's ``step`` is set to 1 (smaller than a row): undecodable.
    duplicate_stamp_frame : int
        Image and detections of this frame are sent twice (a driver re-sending a frame).
    gap_frames : tuple of int
        First and last frame dropped from every topic (a gap in the stream).
    nan_detection_frame : int
        A detection with NaN coordinates is added.
    resize_from_frame : int
        From this frame on, images are scaled by ``resize_scale`` (and detections with them).
    resize_scale : float
    unsupported_encoding_frame : int
        The image claims ``yuv422`` (not decodable here).
    zero_size_frame : int
        The image is 0 x 0 with no data.
    out_of_order_frame : int
        This frame's messages are sent after the next frame's (its stamp is then stale).
    flood_frame : int
        2000 extra detections (more than detection_node's ``max_detections``, 300 by default).
    """

    corrupt_image_frame: int = 20
    duplicate_stamp_frame: int = 30
    gap_frames: tuple[int, int] = (41, 45)
    nan_detection_frame: int = 50
    resize_from_frame: int = 70
    resize_scale: float = 0.5
    unsupported_encoding_frame: int = 25
    zero_size_frame: int = 35
    out_of_order_frame: int = 60
    flood_frame: int = 65
    flood_count: int = 2000

    def cases(self) -> dict[str, str]:
        """Case name -> what was injected."""
        first, last = self.gap_frames
        return {"corrupt image": f"frame {self.corrupt_image_frame}: image step 1",
                "duplicate stamp": f"frame {self.duplicate_stamp_frame} sent twice",
                "gap": f"frames {first}-{last} dropped",
                "NaN detection": f"frame {self.nan_detection_frame}: one detection with NaN coordinates",
                "resolution change": f"frames {self.resize_from_frame}+ scaled by {self.resize_scale}",
                "unsupported encoding": f"frame {self.unsupported_encoding_frame}: encoding yuv422",
                "zero-size image": f"frame {self.zero_size_frame}: 0 x 0 image",
                "out-of-order stamp": f"frame {self.out_of_order_frame} sent after frame {self.out_of_order_frame + 1}",
                "detection flood": f"frame {self.flood_frame}: {self.flood_count} extra detections"}

    def expected_counters(self, flood_total: int, max_detections: int = 300) -> dict[str, int]:
        """Return what the nodes should count for this plan, given the detections in the flooded frame.

        Keys starting with ``detection_node.`` name detection_node's counters.
        """
        return {"undecodable_images": 3,  # corrupt step, unsupported encoding, zero size
                "duplicate_stamps": 1,
                # the dropped frames, and the frame sent late leaves a hole of one frame before it
                "gaps": 2, "stale_stamps": 1,
                "detection_node.invalid_detections": 1,
                "detection_node.detections_over_limit": max(0, flood_total - max_detections),
                "resolution_changes": 1}


def _frame_of(stamp_ns: int, start_ns: int, period_ns: float) -> int:
    return int(round((stamp_ns - start_ns) / period_ns)) + 1


def inject_faults(bag: Path, out: Path, plan: FaultPlan, frame_rate: float, start_time: float = 1.0) -> dict:
    """Rewrite ``bag`` into ``out`` with the faults of ``plan``; returns what the tracker should count.

    Returns
    -------
    dict with ``detection_messages`` (frames the tracker must answer) and the expected counters.
    """
    from rosbags.rosbag2 import Writer

    store = typestore()
    start_ns, period_ns = int(round(start_time * 1e9)), 1e9 / frame_rate
    first_gap, last_gap = plan.gap_frames
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    detection_messages, flood_total = 0, 0
    try:
        with Writer(staging / out.name, version=9) as writer:
            connections = {}
            for message in read_bag(bag):
                if message.topic == GROUND_TRUTH_TOPIC:
                    continue
                msg = store.deserialize_cdr(message.data, message.msgtype)
                frame = _frame_of(msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec, start_ns,
                                  period_ns)
                if first_gap <= frame <= last_gap:
                    continue
                scale = plan.resize_scale if frame >= plan.resize_from_frame else 1.0
                if message.topic == IMAGE_TOPIC:
                    msg = _fault_image(msg, frame, plan, scale)
                elif message.topic == DETECTIONS_TOPIC:
                    msg = _fault_detections(store, msg, frame, plan, scale)
                    if frame == plan.flood_frame:
                        flood_total = len(msg.detections)
                if message.topic not in connections:
                    connections[message.topic] = writer.add_connection(message.topic, message.msgtype,
                                                                       typestore=store)
                log_time = message.timestamp_ns
                if frame == plan.out_of_order_frame:  # sent between the next frame and the one after it
                    log_time += int(round(1.5 * period_ns))
                copies = 2 if frame == plan.duplicate_stamp_frame else 1
                for copy_index in range(copies):
                    writer.write(connections[message.topic], log_time + copy_index,
                                 store.serialize_cdr(msg, message.msgtype))
                if message.topic == DETECTIONS_TOPIC:
                    detection_messages += copies
        os.replace(staging / out.name, out)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    # The NaN detection and the flood are handled by detection_node, which relays the bag's detections.
    return {"detection_messages": detection_messages, "expected_counters": plan.expected_counters(flood_total)}


def _fault_image(msg, frame: int, plan: FaultPlan, scale: float):
    if scale != 1.0:
        pixels = np.asarray(msg.data, np.uint8).reshape(msg.height, msg.width, 3)
        pixels = cv2.resize(pixels, (int(msg.width * scale), int(msg.height * scale)), interpolation=cv2.INTER_AREA)
        msg.height, msg.width = pixels.shape[:2]
        msg.step, msg.data = msg.width * 3, np.ascontiguousarray(pixels).reshape(-1)
    if frame == plan.corrupt_image_frame:
        msg.step = 1
    if frame == plan.unsupported_encoding_frame:
        msg.encoding = "yuv422"
    if frame == plan.zero_size_frame:
        msg.height = msg.width = msg.step = 0
        msg.data = np.zeros(0, np.uint8)
    return msg


def _fault_detections(store, msg, frame: int, plan: FaultPlan, scale: float):
    for detection in msg.detections:
        centre = detection.bbox.center.position
        centre.x, centre.y = centre.x * scale, centre.y * scale
        detection.bbox.size_x, detection.bbox.size_y = detection.bbox.size_x * scale, detection.bbox.size_y * scale
    if frame == plan.nan_detection_frame:
        bad = detection_array(store, msg.header, np.array([[np.nan, 10.0, 20.0, 40.0]]), np.array([0.9]), [""])
        msg.detections = list(msg.detections) + list(bad.detections)
    if frame == plan.flood_frame:
        rng = np.random.default_rng(frame)
        boxes = np.column_stack([rng.uniform(0, 600, plan.flood_count), rng.uniform(0, 400, plan.flood_count),
                                 np.full(plan.flood_count, 20.0), np.full(plan.flood_count, 50.0)])
        flood = detection_array(store, msg.header, boxes, rng.uniform(0.1, 0.5, plan.flood_count),
                                [""] * plan.flood_count)
        msg.detections = list(msg.detections) + list(flood.detections)
    return msg


def live_fault_run(out: Path, plan: FaultPlan | None = None, frames: int = 100, fps: float = 25.0,
                   env: dict[str, str] | None = None, timeout: float = 120.0) -> dict:
    """Play a fault bag through the five-node graph; frames in/out, counters, exit codes.

    ``out`` must be empty or an earlier output of this function (see :func:`~cnn_fct_tracker.graph.claim_output_dir`).
    """
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate
    from cnn_fct_tracker.graph import Graph, GraphConfig, claim_output_dir, remove_earlier_output, ros_environment

    plan = plan or FaultPlan()
    out = claim_output_dir(out, "robustness", program="cnn-fct-lab")
    root = generate(SynthConfig(name="FAULTS", num_frames=frames, frame_rate=fps, num_walkers=4, scenarios=()),
                    out / "data")
    clean = mot2bag(root, Path(tempfile.mkdtemp(dir=out)) / "bag", BagOptions(start_time=1.0))
    faulty = out / "fault_bag"
    if faulty.exists() or faulty.is_symlink():  # only ever an earlier run's: the folder carries the marker
        remove_earlier_output(faulty, out, "robustness")
    expected = inject_faults(clean, faulty, plan, fps)
    shutil.rmtree(clean.parent, ignore_errors=True)
    report, detection_report = out / "tracker_report.json", out / "detection_report.json"
    config = GraphConfig(bag_path=faulty, output_path=out / "tracks.txt", frame_rate=fps, start_time=1.0,
                         log_dir=out / "logs", node_parameters={
                             "detection_node": {"backend": "public", "report_path": str(detection_report)},
                             # Images are decoded only for appearance; the FCT needs them.
                             # Detections wait for their image however late it is on a loaded machine
                             # (the bag has fewer frames than this): every broken image is then seen.
                             "tracker_node": {"report_path": str(report), "use_fct": "true", "min_hits": "1",
                                              "pairing_cache_size": "500"}})
    graph = Graph(config, env or ros_environment())
    graph.start()
    try:
        player_code = graph.wait_for_player(timeout=timeout)
        # The tracker answers the last frames a moment after the player is done (seconds on a
        # loaded machine); its report is rewritten once a second while it runs.
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and not graph.failed():
            if report.is_file() and json.loads(report.read_text())["counters"].get("tracks_out", 0) \
                    >= expected["detection_messages"]:
                break
            time.sleep(0.5)
        time.sleep(1.0)  # and a moment more, to see that nothing extra comes out
        alive = {name: process.poll() is None for name, process in graph.processes.items() if name != "bag_player"}
    finally:
        codes = graph.stop()
    data = json.loads(report.read_text())
    counters = dict(data["counters"])
    counters.update({f"detection_node.{k}": v for k, v in json.loads(detection_report.read_text())["counters"].items()})
    checks = {name: counters.get(name) == value for name, value in expected["expected_counters"].items()}
    checks["every frame answered"] = counters["detections_in"] == counters["tracks_out"] \
        == counters["detection_node.outputs"] == expected["detection_messages"]
    return {"cases": plan.cases(), "detection_messages_in_bag": expected["detection_messages"],
            "detections_in": counters["detections_in"], "tracks_out": counters["tracks_out"],
            "expected_counters": expected["expected_counters"], "counters": counters, "checks": checks,
            "player_exit_code": player_code, "nodes_alive_at_end": alive, "exit_codes": codes,
            "survived": all(checks.values()) and all(alive.values()) and all(c == 0 for c in codes.values())}


def _report_markdown(result: dict, command: str) -> str:
    lines = ["# cnn_fct_tracker robustness report", "", f"Command: `{command}`", "",
             f"Machine: {platform.platform()}, Python {platform.python_version()}, {os.cpu_count()} CPUs", ""]
    live = result.get("fault_bag")
    if live is not None:
        lines += ["## Faults injected into a bag, played through the live graph", "",
                  "| case | injected | counted (tracker_node unless named) | expected |", "|---|---|---|---|"]
        names = {"corrupt image": "undecodable_images", "duplicate stamp": "duplicate_stamps", "gap": "gaps",
                 "NaN detection": "detection_node.invalid_detections", "resolution change": "resolution_changes",
                 "unsupported encoding": "undecodable_images", "zero-size image": "undecodable_images",
                 "out-of-order stamp": "stale_stamps", "detection flood": "detection_node.detections_over_limit"}
        for case, what in live["cases"].items():
            counter = names[case]
            lines.append(f"| {case} | {what} | {counter} = {live['counters'].get(counter)} | "
                         f"{live['expected_counters'][counter]} |")
        lines += ["", "Counters shared by several cases count them together: `undecodable_images` the three broken "
                      "images, `gaps` the dropped frames and the one-frame hole the late frame leaves behind it.",
                  "", f"Frames: {live['detection_messages_in_bag']} detection messages in the bag, "
                      f"{live['detections_in']} received, {live['tracks_out']} tracks messages out.",
                  f"Processes alive at the end: {live['nodes_alive_at_end']}; exit codes {live['exit_codes']}.",
                  f"**Survived: {'yes' if live['survived'] else 'NO'}** (checks: {live['checks']})", ""]
    soak = result.get("core_soak")
    if soak is not None:
        lines += [f"## Core tracker over {soak['frames']} frames (memory and latency over time)", "",
                  "| frame | RSS (MiB) | p50 ms | p95 ms | tracks |", "|---|---|---|---|---|"]
        lines += [f"| {row['frame']} | {row['rss_kib'] / 1024:.1f} | {row['p50_ms']:.3f} | {row['p95_ms']:.3f} | "
                  f"{row['tracks']} |" for row in soak["series"]]
        lines += ["", f"Memory growth after warm-up: {100 * soak['memory_growth_after_warmup']:.2f} %.", ""]
    return "\n".join(lines) + "\n"


def run_robustness(out_dir: Path, *, soak_frames: int = 10_000, live: bool = True,
                   domain_id: int | None = None) -> tuple[Path, bool]:
    """Run the robustness checks (``cnn-fct-lab robustness``) into ``out_dir``.

    Parameters
    ----------
    soak_frames : frames through the core tracker (0: no core soak)
    live : play the fault bag through the live graph
    domain_id : ROS domain of the live run (None: as :func:`cnn_fct_tracker.graph.ros_environment` chooses)

    Returns
    -------
    The path of ``robustness.md`` (``robustness.json`` beside it) and whether the graph survived the faults.
    """
    from cnn_fct_tracker.graph import claim_output_dir, ros_environment

    from .soak import core_soak

    if soak_frames < 0:  # before the folder is claimed: a refused run leaves nothing
        raise ValueError(f"--soak-frames must be >= 0 (0: no core soak), got {soak_frames}")
    out = claim_output_dir(Path(out_dir), "robustness", program="cnn-fct-lab")
    plan = FaultPlan()
    result: dict = {"plan": asdict(plan)}
    # Cases: the fault bag's (all played in one run, so they are done together) and the core soak.
    cases = (len(plan.cases()) if live else 0) + (1 if soak_frames else 0)
    with progress(cases, "robustness", unit="case") as bar:
        if live:
            bar.set_postfix(now="fault bag")
            result["fault_bag"] = live_fault_run(out / "fault_bag_run", plan, env=ros_environment(domain_id))
            bar.update(len(plan.cases()))
        if soak_frames:
            bar.set_postfix(now="core soak")
            with progress(soak_frames, "core soak", leave=False) as frames:
                result["core_soak"] = core_soak(soak_frames, on_frame=frames.update_to)
            bar.update()
    command = f"cnn-fct-lab robustness --out-dir {out_dir} --soak-frames {soak_frames}"
    atomic_write_text(out / "robustness.json", json.dumps(result, indent=2, default=str))
    atomic_write_text(out / "robustness.md", _report_markdown(result, command))
    return out / "robustness.md", bool(result.get("fault_bag", {}).get("survived", True))

# SPDX-License-Identifier: Apache-2.0
"""``cnn-fct-lab soak``: long runs.

Memory after warm-up and latency at the start and at the end, for the core tracker (a synthetic
detection stream) and for the live node graph (a looping bag).
"""

from __future__ import annotations

import json
import math
import time
from pathlib import Path
from typing import Callable

import numpy as np

from cnn_fct_tracker.core.data.mot import atomic_write_text
from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig
from cnn_fct_tracker.progress import progress


def detection_stream(frames: int, seed: int = 0, width: float = 1280.0, height: float = 720.0):
    """People entering, crossing and leaving for ``frames`` frames, with noise, misses and false positives."""
    rng = np.random.default_rng(seed)
    people: list[list[float]] = []
    for _ in range(frames):
        while len(people) < 20:
            h = rng.uniform(60, 200)
            side = rng.random() < 0.5
            people.append([-0.4 * h if side else width, rng.uniform(0, height - h), 0.4 * h, h,
                           rng.uniform(1, 4) * (1 if side else -1)])
        for p in people:
            p[0] += p[4]
        people = [p for p in people if -p[2] <= p[0] <= width]
        boxes = np.array([p[:4] for p in people])
        keep = rng.random(len(boxes)) > 0.05
        boxes = boxes[keep] + rng.normal(0, 2, (int(keep.sum()), 4))
        false = rng.uniform([0, 0, 20, 50], [width, height, 60, 150], (rng.poisson(1), 4))
        all_boxes = np.concatenate([boxes, false])
        scores = np.concatenate([rng.uniform(0.5, 1.0, len(boxes)), rng.uniform(0.1, 0.6, len(false))])
        yield Detections.from_tlwh(all_boxes, scores)


def core_soak(frames: int = 10_000, warmup: int = 1000, config: TrackerConfig | None = None,
              on_frame: Callable[[int], None] | None = None) -> dict:
    """Run the core tracker over a long stream; report resident memory and latency percentiles.

    Memory is the process's resident set (tracemalloc would slow every allocation and make the
    latency drift it is meant to detect). ``on_frame`` is called after each frame with the frames done
    (outside the timed update). A run shorter than two warm-ups measures with a warm-up of half its frames.

    Raises
    ------
    ValueError
        ``frames`` < 2 (no warm-up and window to compare), naming ``--frames``.
    """
    if isinstance(frames, bool) or not isinstance(frames, int) or frames < 2:
        raise ValueError(f"--frames must be an integer >= 2 (a warm-up and a window to compare), got {frames!r}")
    warmup = max(1, min(warmup, frames // 2))
    tracker = Tracker(config)
    ms, memory, series = [], {}, []
    for index, detections in enumerate(detection_stream(frames), start=1):
        start = time.perf_counter()
        tracker.update(detections)
        ms.append((time.perf_counter() - start) * 1e3)
        if index == warmup:
            memory["rss_kib_after_warmup"] = _rss_kib()
        if index % warmup == 0:  # one row per window: memory and latency over time
            window = np.asarray(ms[-warmup:])
            series.append({"frame": index, "rss_kib": _rss_kib(), "p50_ms": round(float(np.median(window)), 3),
                           "p95_ms": round(float(np.percentile(window, 95)), 3), "tracks": tracker.track_count})
        if on_frame is not None:
            on_frame(index)
    memory["rss_kib_end"] = _rss_kib()
    first, last = np.asarray(ms[warmup:2 * warmup]), np.asarray(ms[-warmup:])
    growth = (memory["rss_kib_end"] - memory["rss_kib_after_warmup"]) / max(memory["rss_kib_after_warmup"], 1)
    return {"frames": frames, "warmup": warmup, **memory, "memory_growth_after_warmup": round(growth, 4),
            "latency_ms_start": _latency_summary(first), "latency_ms_end": _latency_summary(last),
            "tracks_at_end": tracker.track_count, "series": series}


def _latency_summary(ms: np.ndarray) -> dict[str, float]:
    return {"p50": round(float(np.median(ms)), 3), "p95": round(float(np.percentile(ms, 95)), 3)}


def _rss_kib(pid: int | str = "self") -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def live_run(out: Path, frames: int, fps: float = 25.0, walkers: int = 5, loop_frames: int | None = None,
             env: dict[str, str] | None = None, on_second: Callable[[int], None] | None = None) -> dict:
    """Run the node graph on a synthetic bag: ``frames`` frames at ``fps``.

    A shorter bag is looped if ``loop_frames`` is given. Reports frame accounting, latency (image
    published -> tracks published) and the tracker process's resident memory over time. ``out`` must be
    empty or an earlier output of this function (see :func:`~cnn_fct_tracker.graph.claim_output_dir`).
    ``on_second`` is called about once a second with the whole seconds since the graph started (the replay
    takes ``frames / fps`` of them).
    """
    from cnn_fct_tracker.bags import BagOptions, mot2bag
    from cnn_fct_tracker.core.data.synth import SynthConfig, generate
    from cnn_fct_tracker.graph import (
        Graph,
        GraphConfig,
        claim_output_dir,
        latency_summary,
        remove_earlier_output,
        ros_environment,
    )

    out = claim_output_dir(out, "soak", program="cnn-fct-lab")
    length = loop_frames or frames
    root = generate(SynthConfig(name="LIVE", num_frames=length, frame_rate=fps, num_walkers=walkers), out / "data")
    bag = out / "bag"
    if bag.exists() or bag.is_symlink():  # an earlier run's, perhaps of another length: never reused
        remove_earlier_output(bag, out, "soak")
    mot2bag(root, bag, BagOptions(start_time=1.0))
    report, player_log = out / "tracker_report.json", out / "player_publish_times.json"
    player = {"publish_log_path": str(player_log)}
    if loop_frames:
        player.update(loop="true", exit_when_done="false")
    config = GraphConfig(bag_path=bag, output_path=out / "tracks.txt", frame_rate=fps, log_dir=out / "logs",
                         node_parameters={"bag_player": player, "tracker_node": {"report_path": str(report)}})
    graph = Graph(config, env or ros_environment())
    graph.start()
    rss, started = [], time.monotonic()
    try:
        while not graph.failed():
            time.sleep(1.0)
            rss.append(_rss_kib(graph.processes["tracker_node"].pid))
            if on_second is not None:
                on_second(int(time.monotonic() - started))
            if loop_frames is None and graph.processes["bag_player"].poll() is not None:
                time.sleep(2.0)
                break
            if loop_frames is not None and time.monotonic() - started > frames / fps + 3:
                break
    finally:
        codes = graph.stop()
    data = json.loads(report.read_text())
    processing = np.array([f[2] for f in data["frames"]])
    head, tail = processing[:200], processing[-200:]
    warm = rss[min(5, len(rss) - 1)] if rss else 0
    result = {"frames_processed": int(len(processing)), "fps": fps, "walkers": walkers, "exit_codes": codes,
              "tracker_rss_kib_after_warmup": warm, "tracker_rss_kib_end": rss[-1] if rss else 0,
              "rss_growth_after_warmup": round((rss[-1] - warm) / max(warm, 1), 4) if rss else None,
              "processing_ms_start": {"p50": round(float(np.median(head)), 3),
                                      "p95": round(float(np.percentile(head, 95)), 3)},
              "processing_ms_end": {"p50": round(float(np.median(tail)), 3),
                                    "p95": round(float(np.percentile(tail, 95)), 3)}}
    if loop_frames is None:
        result["accounting_and_latency"] = latency_summary(player_log, report, config.image_topic)
    else:
        result["counters"] = data["counters"]
    return result


def _live_with_progress(description: str, out: Path, frames: int, fps: float, **options) -> dict:
    """Return :func:`live_run`, with a bar of the replay's seconds on a terminal (its clock, not its frames)."""
    seconds = math.ceil(frames / fps)
    with progress(seconds, description, unit="s") as bar:
        # The graph starts before the replay and drains after it: the bar stops at the replay's length.
        return live_run(out, frames, fps=fps, on_second=lambda done: bar.update_to(min(done, seconds)), **options)


def run_soak(out_dir: Path, *, frames: int = 10_000, live_frames: int = 0, rate_test: bool = False,
             domain_id: int | None = None) -> dict:
    """Run the soak (``cnn-fct-lab soak``) into ``out_dir``; write and return its ``soak.json`` content.

    Parameters
    ----------
    frames : frames through the core tracker
    live_frames : frames through the live graph (0: no live run)
    rate_test : also replay 300 frames of 640x480 at 30 FPS with 20 walkers through the live graph
    domain_id : ROS domain of the live runs (None: as :func:`cnn_fct_tracker.graph.ros_environment` chooses)
    """
    from cnn_fct_tracker.graph import claim_output_dir, ros_environment

    out = claim_output_dir(Path(out_dir), "soak", program="cnn-fct-lab")
    env = ros_environment(domain_id) if live_frames or rate_test else None
    with progress(frames, "soak core") as bar:
        result = {"core": core_soak(frames, on_frame=bar.update_to)}
    if live_frames:
        result["live"] = _live_with_progress("soak live", out / "live", live_frames, 25.0, loop_frames=200, env=env)
    if rate_test:
        result["live_30fps_20_walkers"] = _live_with_progress("soak 30 FPS", out / "rate", 300, 30.0, walkers=20,
                                                              env=env)
    atomic_write_text(out / "soak.json", json.dumps(result, indent=2))
    return result

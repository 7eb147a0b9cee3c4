# SPDX-License-Identifier: Apache-2.0
"""Tracker scale curve for ``cnn-fct-lab bench``: median ms/frame of the tracker core at 10 to 1000 objects.

Our tracker (detections only) and the peers (Roboflow ``trackers`` ByteTrack and SORT, boxmot
ByteTrack and OC-SORT) run on the same synthetic detections: constant-velocity pedestrians at a
fixed density in a virtual image sized for the object count, 5 % missed detections, small box
jitter, scores in [0.5, 1.0]. The detections are generated once here and written to ``.npz``
files; ``tools/benchmarks/run_peers.py --scale`` times the peers on exactly those arrays in the bench
environment, and ours is timed in this process the same way: only the tracker's update call, the
first frames excluded. Runs alternate on each object count (ours, peers, ours, peers, ...) so load
drift hits both, and each figure is the best of the repeats' medians.
"""

from __future__ import annotations

import dataclasses
import json
import os
import platform
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from cnn_fct_tracker.core.detections import Detections
from cnn_fct_tracker.core.tracking.tracker import Tracker, TrackerConfig

REPO = Path(__file__).resolve().parents[2]
OURS = "cnn_fct (ours)"
#: The peers of the scale curve, in report order; the ratio column is ours / the first.
SCALE_PEERS = ("trackers_bytetrack", "trackers_sort", "boxmot_bytetrack", "boxmot_ocsort")
REFERENCE = "trackers_bytetrack"
OBJECT_COUNTS = (10, 50, 200, 1000)
#: Frames generated per object count (warm-up included); fewer at 1000 objects to stay in budget.
DEFAULT_FRAMES = {10: 300, 50: 300, 200: 200, 1000: 80}
WARMUP_FRAMES = 10
#: Pixels of image per person: 50 people in a 1920x1080 frame (a busy MOT17 street scene).
AREA_PER_OBJECT = 1920 * 1080 / 50
GROWTH = (50, 1000)


@dataclasses.dataclass(frozen=True)
class ScaleScene:
    """Parameters of one synthetic detection stream.

    Attributes
    ----------
    num_objects : int
        People in the scene, all of them in view in every frame.
    num_frames : int
    seed : int
        The stream is a function of ``(seed, num_objects)`` and the other fields.
    miss_rate : float
        Probability that a person's detection is missing in a frame.
    jitter : float
        Standard deviation of the box noise, as a fraction of the box's width (x, w) or height (y, h).
    score_range : (float, float)
        Scores are uniform in this range (both ByteTrack stages see detections).
    frame_rate : float
    """

    num_objects: int
    num_frames: int
    seed: int = 0
    miss_rate: float = 0.05
    jitter: float = 0.02
    score_range: tuple[float, float] = (0.5, 1.0)
    frame_rate: float = 30.0


@dataclasses.dataclass(frozen=True)
class ScaleDetections:
    """A generated stream: every frame's boxes, concatenated.

    Attributes
    ----------
    boxes_tlwh : (M, 4) float array
        All frames' boxes; frame ``k`` (0-based) is ``boxes_tlwh[offsets[k]:offsets[k + 1]]``.
    scores : (M,) float array
    offsets : (F + 1,) int array
    width, height : float
        The virtual image every box lies in.
    num_objects : int
    frame_rate : float
    """

    boxes_tlwh: np.ndarray
    scores: np.ndarray
    offsets: np.ndarray
    width: float
    height: float
    num_objects: int
    frame_rate: float

    @property
    def num_frames(self) -> int:
        return len(self.offsets) - 1

    def frame(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """(boxes_tlwh, scores) of frame ``k`` (0-based)."""
        a, b = self.offsets[k], self.offsets[k + 1]
        return self.boxes_tlwh[a:b], self.scores[a:b]

    def save(self, path: Path) -> Path:
        """Write as ``.npz`` (what ``tools/benchmarks/run_peers.py --scale`` reads)."""
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, boxes_tlwh=self.boxes_tlwh, scores=self.scores, offsets=self.offsets,
                 width=self.width, height=self.height, num_objects=self.num_objects, frame_rate=self.frame_rate)
        return path

    @classmethod
    def load(cls, path: Path) -> "ScaleDetections":
        """Read a file written by :meth:`save`."""
        with np.load(path) as data:
            return cls(data["boxes_tlwh"], data["scores"], data["offsets"], float(data["width"]),
                       float(data["height"]), int(data["num_objects"]), float(data["frame_rate"]))


def world_size(num_objects: int) -> tuple[float, float]:
    """(width, height) of a 16:9 virtual image holding ``num_objects`` people at :data:`AREA_PER_OBJECT`."""
    area = max(num_objects, 1) * AREA_PER_OBJECT
    width = float(np.sqrt(area * 16 / 9))
    return width, area / width


def generate_detections(scene: ScaleScene) -> ScaleDetections:
    """Constant-velocity pedestrians bouncing inside the virtual image, with misses, jitter and scores.

    Heights are 60-220 px, widths 0.35-0.5 of the height, speeds 0.5-3 % of the height per frame in
    a random direction (about 0.25-1.5 m/s at 30 FPS). A person reaching the image border reflects.
    Each frame's detections come in a random order.
    """
    rng = np.random.default_rng([scene.seed, scene.num_objects])
    n = scene.num_objects
    width, height = world_size(n)
    h = rng.uniform(60.0, 220.0, n)
    w = h * rng.uniform(0.35, 0.5, n)
    x, y = rng.uniform(0, width - w), rng.uniform(0, height - h)
    angle, speed = rng.uniform(0, 2 * np.pi, n), h * rng.uniform(0.005, 0.03, n)
    vx, vy = speed * np.cos(angle), speed * np.sin(angle)
    size = np.stack([w, h, w, h], axis=1)
    boxes, scores, offsets = [], [], [0]
    for _ in range(scene.num_frames):
        noisy = np.stack([x, y, w, h], axis=1) + rng.normal(0.0, scene.jitter, (n, 4)) * size
        noisy[:, 2:] = np.maximum(noisy[:, 2:], 2.0)
        noisy[:, 0] = np.clip(noisy[:, 0], 0.0, width - noisy[:, 2])
        noisy[:, 1] = np.clip(noisy[:, 1], 0.0, height - noisy[:, 3])
        score = rng.uniform(*scene.score_range, n)
        seen = rng.permutation(np.flatnonzero(rng.random(n) >= scene.miss_rate))
        boxes.append(noisy[seen])
        scores.append(score[seen])
        offsets.append(offsets[-1] + len(seen))
        x, y = x + vx, y + vy
        for pos, vel, limit in ((x, vx, width - w), (y, vy, height - h)):
            low, high = pos < 0, pos > limit
            pos[low] = -pos[low]
            pos[high] = 2 * limit[high] - pos[high]
            vel[low | high] = -vel[low | high]
    return ScaleDetections(np.concatenate(boxes), np.concatenate(scores), np.asarray(offsets, np.int64),
                           width, height, n, scene.frame_rate)


def time_ours(detections: ScaleDetections, config: TrackerConfig, warmup: int = WARMUP_FRAMES) -> dict:
    """Median ms of ``Tracker.update`` over the frames after ``warmup``, on prebuilt :class:`Detections`."""
    frames = [Detections.from_tlwh(*detections.frame(k)) for k in range(detections.num_frames)]
    tracker = Tracker(config, frame_rate=detections.frame_rate)  # the peers get the same rate
    ms, reported = [], 0
    for k, frame in enumerate(frames):
        start = time.perf_counter()
        out = tracker.update(frame, dt=1.0)
        elapsed = (time.perf_counter() - start) * 1e3
        if k >= warmup:
            ms.append(elapsed)
        reported = len(out)
    return {"ms_median": float(np.median(ms)), "frames_timed": len(ms), "tracks_last_frame": reported}


class PeerWorker:
    """``tools/benchmarks/run_peers.py --scale-serve`` in the bench environment, timing the peers on request.

    One process for the whole run (torch is imported once); :meth:`time` never raises: a peer
    that could not run, or a worker that could not start or died, gives ``{"error": reason}``.

    Parameters
    ----------
    bench_python : Path, optional
        Python of the environment with the peers; None reports every peer as not available.
    peers : tuple of str
    warmup : int
        Frames at the start of each stream that are not timed.
    """

    def __init__(self, bench_python: Path | None, peers: tuple[str, ...] = SCALE_PEERS,
                 warmup: int = WARMUP_FRAMES) -> None:
        self.peers = peers
        self.environment: dict = {}
        self._stderr = tempfile.TemporaryFile(mode="w+")
        self._process: subprocess.Popen | None = None
        self._failure: str | None = None
        if bench_python is None:
            self._failure = "no bench environment (pass --bench-python; make bench-setup creates .venv-bench)"
            return
        command = [str(bench_python), str(REPO / "tools" / "benchmarks" / "run_peers.py"), "--scale-serve",
                   "--peers", ",".join(peers), "--warmup", str(warmup)]
        try:
            self._process = subprocess.Popen(command, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                             stderr=self._stderr, text=True, bufsize=1)
        except OSError as error:
            self._failure = f"run_peers.py did not start: {error}"

    def _stderr_tail(self) -> str:
        self._stderr.seek(0)
        return self._stderr.read().strip()[-600:]

    def time(self, path: Path) -> dict[str, dict]:
        """Return {peer: {"ms_median", "frames_timed", "tracks_last_frame"} or {"error"}} for one file."""
        if self._failure is None and self._process is not None:
            try:
                self._process.stdin.write(f"{path}\n")
                self._process.stdin.flush()
                for line in self._process.stdout:
                    if line.startswith('{"scale"'):
                        payload = json.loads(line)
                        self.environment = payload.get("environment", self.environment)
                        return payload["scale"][str(path)]
                self._failure = f"run_peers.py exited ({self._process.wait()}): {self._stderr_tail()}"
            except (OSError, ValueError, KeyError) as error:
                self._failure = f"run_peers.py failed: {error}: {self._stderr_tail()}"
        return {peer: {"error": self._failure} for peer in self.peers}

    def close(self) -> None:
        """End the worker (it exits at the end of its input)."""
        if self._process is not None:
            try:
                self._process.stdin.close()
                self._process.wait(timeout=30)
            except (OSError, subprocess.TimeoutExpired):
                self._process.kill()
                self._process.wait()
            self._process = None
        self._stderr.close()


def machine_info() -> dict:
    """CPU model, cores, OS, Python and numpy versions of this process."""
    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {"cpu_model": cpu, "cpus": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "numpy": np.__version__}


def run_scale(out: Path, config: TrackerConfig, bench_python: Path | None, repeats: int = 3,
              counts: tuple[int, ...] = OBJECT_COUNTS, frames: dict[int, int] | None = None, seed: int = 0,
              peers: tuple[str, ...] = SCALE_PEERS, command: str = "") -> tuple[str, dict]:
    """Generate the detections, time ours and the peers alternately, and write the plot.

    Parameters
    ----------
    out : Path
        The bench output folder; the detections go to ``out/scale/``, the plot to ``out/scale.png``.
    config : TrackerConfig
        Our tracker's configuration (the caller turns the appearance components off).
    bench_python : Path, optional
        Python of the environment with the peers; without it the peers are reported as not available.
    repeats : int
        Alternating runs; each figure is the best (lowest) of the repeats' medians.

    Returns
    -------
    (str, dict)
        The markdown section and its data for ``report.json``.
    """
    frames = {**DEFAULT_FRAMES, **(frames or {})}
    files, streams = {}, {}
    for n in counts:
        path = generate_detections(ScaleScene(n, frames[n], seed=seed)).save(out / "scale" / f"det_{n}.npz")
        files[n], streams[n] = path, ScaleDetections.load(path)  # ours reads the file the peers read
    runs: dict[str, dict[int, list[float]]] = {name: {n: [] for n in counts} for name in (OURS, *peers)}
    tracks: dict[str, dict[int, int]] = {name: {} for name in (OURS, *peers)}
    errors: dict[str, str] = {}
    worker = PeerWorker(bench_python, peers)
    try:
        for _ in range(repeats):
            for n in counts:  # ours then the peers on each count, so load drift hits both
                result = time_ours(streams[n], config)
                runs[OURS][n].append(result["ms_median"])
                tracks[OURS][n] = result["tracks_last_frame"]
                for peer, entry in worker.time(files[n]).items():
                    if "error" in entry:
                        errors.setdefault(peer, entry["error"])
                    else:
                        runs[peer][n].append(entry["ms_median"])
                        tracks[peer][n] = entry["tracks_last_frame"]
    finally:
        worker.close()
    environment = worker.environment
    best = {name: {n: min(v) for n, v in by_n.items() if v} for name, by_n in runs.items()}
    unavailable = {peer: reason for peer, reason in errors.items() if not any(runs[peer].values())}
    data = {"ms_per_frame": best, "runs": runs, "tracks_last_frame": tracks, "unavailable": unavailable,
            "errors": errors, "frames": {n: frames[n] for n in counts}, "warmup_frames": WARMUP_FRAMES,
            "repeats": repeats, "seed": seed, "world_size": {n: world_size(n) for n in counts},
            "machine": machine_info(), "peer_environment": environment, "command": command}
    return scale_report(data, out), data


def _cell(value: float | None, digits: int = 2) -> str:
    return "—" if value is None or not np.isfinite(value) else f"{value:.{digits}f}"


def scale_report(data: dict, out: Path) -> str:
    """Return the markdown section for ``data`` (as :func:`run_scale` returns it); write ``out/scale.png``.

    ``data`` needs ``ms_per_frame`` ({tracker: {objects: ms}}), ``frames`` ({objects: frames});
    optional keys: ``unavailable``, ``tracks_last_frame``, ``machine``, ``peer_environment``,
    ``command``, ``repeats``, ``warmup_frames``.
    """
    ms = {name: {int(n): v for n, v in by_n.items()} for name, by_n in data["ms_per_frame"].items()}
    counts = sorted(int(n) for n in data["frames"])
    frames = {int(n): v for n, v in data["frames"].items()}
    warmup = data.get("warmup_frames", WARMUP_FRAMES)
    names = [name for name in ms if ms[name]]
    unavailable = data.get("unavailable", {})
    head = ["objects", "frames timed", *names, f"ours / {REFERENCE}"]
    lines = ["| " + " | ".join(head) + " |", "|---" * len(head) + "|"]
    for n in counts:
        ours, ref = ms.get(OURS, {}).get(n), ms.get(REFERENCE, {}).get(n)
        ratio = ours / ref if ours is not None and ref else None
        lines.append(f"| {n} | {frames[n] - warmup} | " + " | ".join(_cell(ms[name].get(n)) for name in names)
                     + f" | {_cell(ratio)} |")
    low, high = GROWTH
    growth = {name: ms[name][high] / ms[name][low] for name in names
              if ms[name].get(low) and ms[name].get(high) is not None}
    if low in counts and high in counts:
        growth_cells = [f"{growth[name]:.1f}×" if name in growth else "—" for name in names]
        lines.append(f"| growth {low}→{high} | | " + " | ".join(growth_cells) + " | |")
    plotted = plot_scale(ms, counts, out / "scale.png")
    env = data.get("peer_environment", {})
    mach = data.get("machine", {})
    text = ("#### Tracker scale (detections only, median ms per frame)\n\n"
            "Synthetic constant-velocity pedestrians (heights 60-220 px, random directions, 16:9 virtual image "
            "sized for 50 people per 1920x1080), 5 % missed detections, 2 % box jitter, scores uniform in "
            f"0.5-1.0, seed {data.get('seed', 0)}; generated once and read from the same `scale/det_N.npz` by "
            f"every tracker. Only the update call is timed, the first {warmup} frames excluded; best of "
            f"{data.get('repeats', 1)} runs alternating on each object count (ours, peers, ours, ...). "
            "Compare only within one run.\n\n"
            + "\n".join(lines) + "\n")
    if unavailable:
        text += "\nNot available: " + "; ".join(f"{peer} ({reason})" for peer, reason in unavailable.items()) + "\n"
    partial = {peer: reason for peer, reason in data.get("errors", {}).items() if peer not in unavailable}
    if partial:
        text += "\nFailed at some object counts: " + "; ".join(f"{p} ({r})" for p, r in partial.items()) + "\n"
    tracks = data.get("tracks_last_frame", {})
    if tracks:
        text += ("\nTracks reported on the last frame: " + "; ".join(
            f"{name} " + "/".join(str(tracks[name].get(n, tracks[name].get(str(n), "—"))) for n in counts)
            for name in names if name in tracks) + f" (at {'/'.join(map(str, counts))} objects)\n")
    if mach:
        text += (f"\nMachine: {mach.get('cpu_model')}, {mach.get('cpus')} cores, {mach.get('platform')}; "
                 f"ours: Python {mach.get('python')}, numpy {mach.get('numpy')}")
        if env:
            text += (f"; peers: Python {env.get('python')}, numpy {env.get('numpy')}, "
                     + ", ".join(f"{k} {v}" for k, v in env.get("packages", {}).items()))
        text += "\n"
    if data.get("command"):
        text += f"\nCommand: `{data['command']}`\n"
    if plotted:
        text += "\n![Tracker scale](scale.png)\n"
    return text


def plot_scale(ms: dict[str, dict[int, float]], counts: list[int], path: Path) -> bool:
    """Log-log plot of ms/frame against objects, one line per tracker; False when nothing to plot."""
    series = {name: sorted(by_n.items()) for name, by_n in ms.items() if by_n}
    if not series:
        return False
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    figure, axis = plt.subplots(figsize=(5.5, 3.6), dpi=120)
    for name, points in series.items():
        axis.plot([p[0] for p in points], [p[1] for p in points], marker="o",
                  linewidth=2.5 if name == OURS else 1.5, label=name)
    axis.set_xscale("log")
    axis.set_yscale("log")
    axis.set_xticks(counts, [str(n) for n in counts])
    axis.set_xlabel("objects per frame")
    axis.set_ylabel("median ms per frame")
    axis.set_title("Tracker core, detections only")
    axis.grid(True, which="both", alpha=0.3)
    axis.legend(fontsize=8)
    figure.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    figure.savefig(path)
    plt.close(figure)
    return True

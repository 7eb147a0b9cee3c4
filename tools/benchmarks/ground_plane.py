# SPDX-License-Identifier: Apache-2.0
"""Ground-plane accuracy on synthetic walkers: writes the results section of docs/ground_plane.md.

    .venv/bin/python tools/benchmarks/ground_plane.py [--out docs/ground_plane.md] [--seeds 5] [--frames 300] \
        [--noise 1.0]

The scene is :mod:`cnn_fct_tracker.core.data.ground_scene`'s (eight people 1.7 m tall walking straight
lines and crossings 5-20 m ahead of a 640x480 camera 2.5 m up, pitched 10° down, with barrel
distortion; box edges with Gaussian pixel noise). Each seed redraws the noise. Reported per range
band: position RMSE of the back-projected box bottoms and of the tracker's Kalman foot points
(``Tracker`` with the default, detections-only configuration), what the propagated covariance
claims that RMSE is, and velocity RMSE. A second table shows what a mounting error costs at
10 m, and a third line the cost of one ``GroundProjector.project`` call. The text between the
report's ``<!-- ground_plane_results -->`` markers is replaced; the rest of the file is kept.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2]))
from cnn_fct_lab.scale_bench import machine_info  # noqa: E402

from cnn_fct_tracker.core.data.ground_scene import (  # noqa: E402
    GroundSamples,
    back_project_detections,
    back_project_tracks,
    band_errors,
    reference_camera,
    walker_scene,
)
from cnn_fct_tracker.core.data.mot import atomic_write_text  # noqa: E402
from cnn_fct_tracker.core.tracking.ground_plane import GroundProjector  # noqa: E402

BEGIN, END = "<!-- ground_plane_results -->", "<!-- /ground_plane_results -->"
#: Velocities of young tracks are still the Kalman filter's zero start: scored from one second on.
WARMUP_SECONDS = 1.0
#: Mounting errors whose cost at 10 m is tabulated (field, offset, unit).
MOUNTING_ERRORS = (("pitch_deg", 0.5, "°"), ("pitch_deg", 1.0, "°"), ("height_m", 0.05, " m"), ("yaw_deg", 1.0, "°"),
                   ("roll_deg", 1.0, "°"))


def merged(parts: list[GroundSamples]) -> GroundSamples:
    """Concatenate the samples of several runs."""
    return GroundSamples(*(np.concatenate([getattr(p, f.name) for p in parts])
                           for f in dataclasses.fields(GroundSamples)))


def accuracy_table(seeds: int, frames: int, noise: float) -> tuple[list[str], int]:
    intrinsics, mounting = reference_camera()
    projector = GroundProjector(intrinsics, mounting)
    scenes = [walker_scene(projector, seed=seed, num_frames=frames, pixel_noise_px=noise) for seed in range(seeds)]
    direct = band_errors(merged([back_project_detections(projector, s, noise) for s in scenes]))
    warmup = int(round(WARMUP_SECONDS * scenes[0].frame_rate))
    tracked = band_errors(merged([back_project_tracks(projector, s) for s in scenes]), warmup_frames=warmup)
    lines = ["| range | boxes | boxes: RMSE | boxes: claimed σ | boxes: velocity RMSE (exact image velocity) "
             "| tracked | tracker: RMSE | tracker: claimed σ | tracker: velocity RMSE |",
             "|---|---|---|---|---|---|---|---|---|"]
    for d, t in zip(direct, tracked):
        lines.append(f"| {d.range_m:g} ± {d.half_width_m:g} m | {d.count} | {d.position_rmse_m:.3f} m "
                     f"| {d.predicted_std_m:.3f} m | {d.velocity_rmse:.3f} m/s | {t.count} | {t.position_rmse_m:.3f} m "
                     f"| {t.predicted_std_m:.3f} m | {t.velocity_rmse:.3f} m/s |")
    return lines, warmup


def mounting_table(frames: int, noise: float) -> list[str]:
    """Boxes of the true camera back-projected with a wrongly measured mounting: RMSE in the 10 m band."""
    intrinsics, mounting = reference_camera()
    scene = walker_scene(GroundProjector(intrinsics, mounting), seed=0, num_frames=frames, pixel_noise_px=noise)
    lines = ["| mounting error | RMSE at 10 ± 2.5 m |", "|---|---|"]
    exact = band_errors(back_project_detections(GroundProjector(intrinsics, mounting), scene, noise), (10.0,))[0]
    lines.append(f"| none | {exact.position_rmse_m:.3f} m |")
    for name, offset, unit in MOUNTING_ERRORS:
        wrong = dataclasses.replace(mounting, **{name: getattr(mounting, name) + offset})
        band = band_errors(back_project_detections(GroundProjector(intrinsics, wrong), scene, noise), (10.0,))[0]
        lines.append(f"| {name} + {offset:g}{unit} | {band.position_rmse_m:.3f} m |")
    return lines


def projection_cost(count: int = 20, repeats: int = 2000) -> float:
    """Median microseconds of one ``project`` call on ``count`` foot points with covariances and velocities."""
    intrinsics, mounting = reference_camera()
    projector = GroundProjector(intrinsics, mounting)
    rng = np.random.default_rng(0)
    uv = np.column_stack([rng.uniform(0, 639, count), rng.uniform(260, 479, count)])
    covariance = np.tile(np.eye(2), (count, 1, 1))
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        projector.project(uv, covariance, uv, covariance)
        times.append(time.perf_counter() - start)
    return float(np.median(times) * 1e6)


def report(seeds: int, frames: int, noise: float, command: str) -> str:
    accuracy, warmup = accuracy_table(seeds, frames, noise)
    machine = machine_info()
    return "\n".join([
        BEGIN,
        f"Measured with `{command}` on {machine['cpu_model']} ({machine['cpus']} cores, shared), "
        f"Python {machine['python']}, numpy {machine['numpy']}: {seeds} noise seeds × {frames} frames at 30 FPS, "
        f"box edges with σ = {noise:g} px; velocities of tracks scored once they are {warmup} frames old.",
        "",
        *accuracy,
        "",
        "What a mounting measured wrong costs (the same boxes, seed 0, back-projected with one field off):",
        "",
        *mounting_table(frames, noise),
        "",
        f"One `GroundProjector.project` call on 20 foot points (with both covariances and velocities), distortion "
        f"on: {projection_cost():.0f} µs median.",
        END,
    ])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=Path(__file__).resolve().parent.parent / "docs" / "ground_plane.md")
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--frames", type=int, default=300)
    parser.add_argument("--noise", type=float, default=1.0, help="σ of the box edges, px")
    args = parser.parse_args(argv)
    if not 1 <= args.seeds <= 100:
        parser.error(f"--seeds must lie in 1..100, got {args.seeds}")
    if not 2 <= args.frames <= 10_000:
        parser.error(f"--frames must lie in 2..10000, got {args.frames}")
    if not (np.isfinite(args.noise) and 0 <= args.noise <= 50):
        parser.error(f"--noise must lie in [0, 50] px, got {args.noise}")
    try:
        text = args.out.read_text()
    except OSError as error:
        parser.error(f"--out {args.out}: cannot read it ({error.strerror})")
    if text.count(BEGIN) != 1 or text.count(END) != 1 or text.index(BEGIN) > text.index(END):
        parser.error(f"--out {args.out}: needs one {BEGIN} ... {END} section to replace")
    command = "python tools/benchmarks/ground_plane.py" + "".join(
        f" --{name} {getattr(args, name)}" for name in ("seeds", "frames", "noise"))
    section = report(args.seeds, args.frames, args.noise, command)
    head, tail = text.split(BEGIN)[0], text.split(END)[1]
    atomic_write_text(args.out, head + section + tail)
    return 0


if __name__ == "__main__":
    sys.exit(main())

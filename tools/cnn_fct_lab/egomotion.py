# SPDX-License-Identifier: Apache-2.0
"""Association after ego-motion (``cnn-fct-lab egomotion``): robot-motion scenes tracked detections-only.

Generates :mod:`cnn_fct_tracker.core.data.ego_motion` scenes (driving forward, turning on the spot,
pan/tilt shake; FRCNN-like detections, no images), tracks every scene with each candidate parameter
set and reports, per motion kind, HOTA / AssA / IDF1 / IDSW and the kinds of the switches
(:mod:`.switches`). A candidate is a base (``defaults``: the ``TrackerConfig`` dataclass; ``preset``:
the params file given, ``config/mot17_public.yaml`` by default) with ``NAME=VALUE`` overrides.
"""

from __future__ import annotations

import json
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.data.ego_motion import EGO_MOTIONS, EgoMotionConfig, generate_ego_motion
from cnn_fct_tracker.core.data.evaluation import combine, evaluate
from cnn_fct_tracker.core.data.mot import MotSequence, atomic_write_text, write_results
from cnn_fct_tracker.core.runtime.pipeline import track_sequence

from . import switches

#: The preset the candidates start from unless a candidate says ``defaults``.
DEFAULT_PRESET = Path(__file__).resolve().parents[2] / "config" / "mot17_public.yaml"
#: Built-in candidates: name -> (base, overrides); what can lose association after ego-motion.
DEFAULT_CANDIDATES: dict[str, tuple[str, tuple[str, ...]]] = {
    "defaults": ("defaults", ()),
    "defaults +consensus_shift": ("defaults", ("consensus_shift=true",)),
    "preset": ("preset", ()),
    "preset -consensus_shift": ("preset", ("consensus_shift=false",)),
    "velocity_std x4": ("preset", ("kalman.velocity_std=0.025",)),
    "velocity_std /4": ("preset", ("kalman.velocity_std=0.0015625",)),
    "position_std x2": ("preset", ("kalman.position_std=0.1",)),
    "position_std /2": ("preset", ("kalman.position_std=0.025",)),
    "gate 6": ("preset", ("gate_threshold=6.0",)),
    "gate 20": ("preset", ("gate_threshold=20.0",)),
    "gate 1000 (off)": ("preset", ("gate_threshold=1000.0",)),
    "first_match_iou 0.1": ("preset", ("first_match_iou=0.1",)),
    "first_match_iou 0.05": ("preset", ("first_match_iou=0.05",)),
    "min_hits 1": ("preset", ("min_hits=1",)),
    "min_hits 3": ("preset", ("min_hits=3",)),
    "new_track_score 0.7": ("preset", ("new_track_score_threshold=0.7",)),
    "max_age 1 s": ("preset", ("max_age_seconds=1.0",)),
    "max_age 3 s": ("preset", ("max_age_seconds=3.0",)),
}
#: Metrics of the report's tables (fractions but IDSW).
REPORTED = ("HOTA", "AssA", "DetA", "IDF1", "IDSW")


@dataclass
class EgoMotionReport:
    """Outcome of :func:`run_egomotion`: ``rows[candidate][motion]`` -> metrics and switch counts.

    ``candidates[name]`` holds the base, the overrides and ``runs``, the folder of its result files.
    """

    motions: list[str]
    sequences: dict[str, list[str]]
    candidates: dict[str, dict]
    rows: dict[str, dict[str, dict[str, float]]] = field(default_factory=dict)
    command: str = ""
    seconds: float = 0.0

    def to_json(self) -> str:
        return json.dumps(self.__dict__, indent=2, sort_keys=True, default=float)

    def to_markdown(self) -> str:
        """Return one table per motion kind (and all combined): metrics and switch kinds per candidate."""
        lines = ["# Association after ego-motion (synthetic, detections only)", "",
                 f"Command: `{self.command}`  ",
                 f"Machine: {platform.node()} ({platform.machine()}), {self.seconds:.0f} s; "
                 f"scenes: {', '.join(n for names in self.sequences.values() for n in names)}", ""]
        columns = [*REPORTED, *switches.KINDS, "undone"]
        for motion in [*self.motions, "all"]:
            lines += [f"## {motion}", "", "| candidate | " + " | ".join(columns) + " |",
                      "|---" * (len(columns) + 1) + "|"]
            for name, per_motion in self.rows.items():
                row = per_motion[motion]
                cells = [f"{row[c]:.0f}" if c not in REPORTED or c == "IDSW" else f"{100 * row[c]:.1f}"
                         for c in columns]
                lines.append(f"| {name} | " + " | ".join(cells) + " |")
            lines.append("")
        return "\n".join(lines)


def parse_candidate(text: str) -> tuple[str, tuple[str, tuple[str, ...]]]:
    """Read ``NAME:BASE[:KEY=VALUE,KEY=VALUE...]`` (BASE ``defaults`` or ``preset``) into (name, (base, overrides))."""
    parts = text.split(":", 2)
    if len(parts) < 2 or not parts[0] or parts[1] not in ("defaults", "preset"):
        raise ValueError(f"--candidate {text!r}: expected NAME:defaults|preset[:KEY=VALUE,...]")
    overrides = tuple(o for o in (parts[2].split(",") if len(parts) == 3 else []) if o)
    if any("=" not in o for o in overrides):
        raise ValueError(f"--candidate {text!r}: every override must be KEY=VALUE")
    return parts[0], (parts[1], overrides)


def scene_configs(motions: list[str], seeds: list[int], num_frames: int) -> list[EgoMotionConfig]:
    """Return one scene per motion and seed; even seeds film at 25 FPS, odd ones at 30 (MOT17's moving cameras)."""
    unknown = [m for m in motions if m not in EGO_MOTIONS]
    if unknown or not motions:
        raise ValueError(f"--motions: unknown {unknown or motions}; choose from {list(EGO_MOTIONS)}")
    if not seeds or any(s < 0 for s in seeds):
        raise ValueError(f"--seeds: expected one or more seeds >= 0, got {seeds}")
    return [EgoMotionConfig(motion=m, seed=s, num_frames=num_frames, frame_rate=25.0 if s % 2 == 0 else 30.0)
            for m in motions for s in seeds]


def run_egomotion(out_dir: Path, motions: list[str], seeds: list[int], num_frames: int = 300,
                  candidates: dict[str, tuple[str, tuple[str, ...]]] | None = None,
                  preset: Path | None = None, command: str = "cnn-fct-lab egomotion") -> EgoMotionReport:
    """Generate the scenes into ``out_dir/scenes``, track them with every candidate, write report.md/json.

    Parameters
    ----------
    out_dir : results go to ``out_dir/runs/<candidate index>/<scene>.txt``
    motions : kinds from :data:`~cnn_fct_tracker.core.data.ego_motion.EGO_MOTIONS`; seeds : one scene per seed each
    num_frames : frames per scene
    candidates : name -> (``defaults`` or ``preset``, ``NAME=VALUE`` overrides); None: :data:`DEFAULT_CANDIDATES`
    preset : the params file ``preset`` means (None: ``config/mot17_public.yaml``)

    Raises
    ------
    ValueError
        A bad motion, seed, candidate or parameter, before any tracking.
    """
    configs = scene_configs(motions, seeds, num_frames)
    preset = Path(preset) if preset else DEFAULT_PRESET
    if not preset.is_file():
        raise ValueError(f"--preset: params file not found: {preset}")
    candidates = candidates or DEFAULT_CANDIDATES
    trackers = {name: config_io.tracker_config_from(preset if base == "preset" else None, overrides=overrides)
                for name, (base, overrides) in candidates.items()}  # every candidate checked before any work
    started = time.perf_counter()
    roots = {m: [generate_ego_motion(c, out_dir / "scenes") for c in configs if c.motion == m] for m in motions}
    report = EgoMotionReport(motions, {m: [r.name for r in rs] for m, rs in roots.items()},
                             {n: {"base": b, "overrides": list(o), "runs": f"runs/{i:03d}"}
                              for i, (n, (b, o)) in enumerate(candidates.items())},
                             command=command)
    for index, (name, tracker) in enumerate(trackers.items()):
        raw, per_motion = [], {}
        for motion, motion_roots in roots.items():
            files = []
            for root in motion_roots:
                path = out_dir / "runs" / f"{index:03d}" / f"{root.name}.txt"
                path.parent.mkdir(parents=True, exist_ok=True)
                write_results(path, track_sequence(MotSequence(root), tracker).rows)
                files.append(path)
            result = evaluate(motion_roots, files)
            motion_raw = [result.raw[MotSequence(r).name] for r in motion_roots]
            raw += motion_raw
            events = [e for r, f in zip(motion_roots, files) for e in switches.sequence_switches(r, f)]
            per_motion[motion] = {**_pick(combine(motion_raw)), **switches.summary(events)}
        per_motion["all"] = {**_pick(combine(raw)), **{k: sum(per_motion[m][k] for m in motions)
                                                       for k in switches.summary([])}}
        report.rows[name] = per_motion
    report.seconds = time.perf_counter() - started
    out_dir.mkdir(parents=True, exist_ok=True)
    atomic_write_text(out_dir / "report.md", report.to_markdown())
    atomic_write_text(out_dir / "report.json", report.to_json() + "\n")
    return report


def _pick(metrics: dict[str, float]) -> dict[str, float]:
    return {m: float(metrics[m]) for m in REPORTED}

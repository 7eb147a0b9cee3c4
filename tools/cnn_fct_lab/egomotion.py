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

import numpy as np
from scipy.optimize import linear_sum_assignment

from cnn_fct_tracker.core import config_io
from cnn_fct_tracker.core.boxes import iou_matrix, tlwh_to_xyxy
from cnn_fct_tracker.core.data.ego_motion import EGO_MOTIONS, EgoMotionConfig, generate_ego_motion
from cnn_fct_tracker.core.data.evaluation import combine, evaluate
from cnn_fct_tracker.core.data.mot import MotSequence, atomic_write_text, write_results
from cnn_fct_tracker.core.runtime.pipeline import track_sequence
from cnn_fct_tracker.run_outputs import claim_output_dir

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
    # a folder of someone else's is refused, nothing in it touched; a rerun replaces its own report
    out_dir = claim_output_dir(Path(out_dir), "egomotion", program="cnn-fct-lab")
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


#: Visibility bins of :func:`measure_detection_noise`'s recall.
VISIBILITY_BINS = ((0.0, 0.5), (0.5, 0.7), (0.7, 1.01))


def measure_detection_noise(sequence_dir: Path) -> dict[str, float]:
    """Measure a sequence's detections against its ground truth, as :class:`DetectionNoise` models them.

    Matches are one to one per frame (Hungarian) at IoU >= 0.5, over the ground truth that counts;
    jitter is a robust standard deviation (1.4826 x the median absolute deviation).

    Returns
    -------
    dict with ``centre_x`` (of the width), ``centre_y`` (of the height), ``log_height``, ``recall <lo>-<hi>``
    per :data:`VISIBILITY_BINS`, ``tp_score_p10``, ``fp_per_frame``, ``fp_score_median``
    """
    sequence = MotSequence(sequence_dir)
    gt, detections = sequence.ground_truth(), sequence.detections()
    counted = gt.consider & (gt.class_ids == 1)
    frames, boxes, visibility = gt.frames[counted], gt.boxes_tlwh[counted], gt.visibility[counted]
    errors, tp_scores, fp_scores, found = [], [], [], np.zeros(len(frames), bool)
    for frame in np.unique(frames):
        rows = np.flatnonzero(frames == frame)
        in_frame = detections.frames == frame
        det_boxes, det_scores = detections.boxes_tlwh[in_frame], detections.scores[in_frame]
        matched = np.zeros(len(det_boxes), bool)
        if len(det_boxes):
            iou = iou_matrix(tlwh_to_xyxy(boxes[rows]), tlwh_to_xyxy(det_boxes))
            for i, j in zip(*linear_sum_assignment(-iou)):
                if iou[i, j] >= 0.5:
                    truth, seen = boxes[rows[i]], det_boxes[j]
                    errors.append([(seen[0] + seen[2] / 2 - truth[0] - truth[2] / 2) / truth[2],
                                   (seen[1] + seen[3] / 2 - truth[1] - truth[3] / 2) / truth[3],
                                   np.log(seen[3] / truth[3])])
                    found[rows[i]], matched[j] = True, True
                    tp_scores.append(det_scores[j])
        fp_scores += det_scores[~matched].tolist()
    if not errors:
        raise ValueError(f"--measure-noise {sequence_dir}: no detection matches its ground truth at IoU 0.5")
    errors_array = np.array(errors)
    spread = 1.4826 * np.median(np.abs(errors_array - np.median(errors_array, axis=0)), axis=0)
    result = {"centre_x": float(spread[0]), "centre_y": float(spread[1]), "log_height": float(spread[2])}
    for low, high in VISIBILITY_BINS:
        in_bin = (visibility >= low) & (visibility < high)
        result[f"recall {low:g}-{min(high, 1.0):g}"] = float(found[in_bin].mean()) if in_bin.any() else float("nan")
    result.update(tp_score_p10=float(np.percentile(tp_scores, 10)),
                  fp_per_frame=len(fp_scores) / len(np.unique(frames)),
                  fp_score_median=float(np.median(fp_scores)) if fp_scores else float("nan"))
    return result


def noise_table(sequence_dirs: list[Path]) -> str:
    """Return :func:`measure_detection_noise` of each sequence as a markdown table."""
    rows = {Path(d).name: measure_detection_noise(Path(d)) for d in sequence_dirs}
    columns = list(next(iter(rows.values())))
    return "\n".join(["| sequence | " + " | ".join(columns) + " |", "|---" * (len(columns) + 1) + "|"]
                     + [f"| {name} | " + " | ".join(f"{row[c]:.3f}" for c in columns) + " |"
                        for name, row in rows.items()])

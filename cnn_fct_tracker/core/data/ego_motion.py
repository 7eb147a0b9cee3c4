# SPDX-License-Identifier: Apache-2.0
"""Synthetic scenes filmed by a moving robot, for detections-only tracking (no images).

A pinhole camera on a robot films people walking on a ground plane. Three motions, the ones a
mobile robot makes (:data:`EGO_MOTIONS`):

``driving_forward``  the robot drives straight ahead at a speed that rises and falls: everything flows
                     out of the focus of expansion (the principal point) and grows, the near faster
``turning``          the robot turns on the spot: fast horizontal pans (peak 60-120 deg/s) that
                     accelerate and brake, with pauses between them
``pan_tilt_shake``   a standing robot whose pan/tilt head shakes: a high-frequency (4-10 Hz) jitter of
                     0.3-0.8 deg in yaw and pitch

Ground truth is the bounding box of each person's projected body cuboid in the image (MOTChallenge
9 columns, class 1, consider 1, visibility from the depth order and the image border); the
detections are derived from it with :class:`DetectionNoise`, a model of public FRCNN detections measured
on MOT17: box jitter proportional to box size, misses that rise with occlusion and small size, false
positives, scores in [0.05, 1]. Every random draw comes from generators seeded by ``EgoMotionConfig.seed``; the
same configuration gives the same bytes. No images are written (``img1/`` is absent): the scenes are
for the ``public`` detections route, the one the unseen MOT17 sequences are judged on.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from ..validation import check_range
from .mot import SEQUENCE_NAME, SequenceInfo, atomic_write_text, write_seqinfo

EGO_MOTIONS = ("driving_forward", "turning", "pan_tilt_shake")
#: Half width and half depth of a person's body cuboid, metres.
BODY_HALF_WIDTH, BODY_HALF_DEPTH = 0.25, 0.15
#: A projected corner nearer than this (metres, along the optical axis) puts the person out of view.
NEAR_PLANE = 0.5
#: People projected smaller than this (pixels high) are not in the ground truth.
MIN_GT_HEIGHT = 12.0


@dataclass(frozen=True)
class DetectionNoise:
    """A public-FRCNN-like detector: what it does to the ground-truth boxes.

    The defaults are measured on the MOT17 training sequences' public FRCNN detections against their
    ground truth (IoU >= 0.5 matches; docs/ego_motion.md): centre jitter 0.02-0.04 of the width in x and
    0.01-0.02 of the height in y, log height jitter 0.02-0.045; recall about 0.05-0.15 below visibility
    0.5, 0.55-0.8 at 0.5-0.7, 0.95-1 above 0.7, and lower for people under 100 px; true detections score
    about 1 (10th percentile 0.91-1), false positives 0.05-0.3 a frame scoring about 0.3-0.5.

    Attributes
    ----------
    centre_noise_x, centre_noise_y : float
        Standard deviation of the centre jitter, as a fraction of the box's width (x) and height (y).
    size_noise : float
        Standard deviation of the log width and log height jitter.
    miss_rate : float
        Probability that a fully visible, large person is missed.
    half_visibility, visibility_width : float
        Visibility at which half the people are detected, and the width of that logistic step.
    min_visibility : float
        People less visible than this are never detected.
    small_height : float
        Boxes lower than this many pixels are missed more often, linearly up to ``small_miss`` at 0 px.
    small_miss : float
    false_positives : float
        Mean number of false positives per frame (Poisson), person-shaped, scored low mostly.
    score_noise : float
        Standard deviation of a true detection's score drop below 1.
    occlusion_score_drop : float
        Score lost per unit of visibility below 0.7.
    """

    centre_noise_x: float = 0.03
    centre_noise_y: float = 0.015
    size_noise: float = 0.03
    miss_rate: float = 0.02
    half_visibility: float = 0.55
    visibility_width: float = 0.06
    min_visibility: float = 0.1
    small_height: float = 100.0
    small_miss: float = 0.8
    false_positives: float = 0.3
    score_noise: float = 0.03
    occlusion_score_drop: float = 1.0

    def __post_init__(self) -> None:
        for name in ("miss_rate", "half_visibility", "min_visibility", "small_miss"):
            check_range("DetectionNoise", name, getattr(self, name), low=0.0, high=1.0)
        check_range("DetectionNoise", "visibility_width", self.visibility_width, low=0.0, low_open=True, high=1.0)
        for name in ("centre_noise_x", "centre_noise_y", "size_noise", "small_height", "false_positives",
                     "score_noise", "occlusion_score_drop"):
            check_range("DetectionNoise", name, getattr(self, name), low=0.0, high=1000.0)


@dataclass(frozen=True)
class EgoMotionConfig:
    """Parameters of one ego-motion scene.

    Attributes
    ----------
    motion : one of :data:`EGO_MOTIONS`
    seed : int
        Seeds every random choice (people, camera path, detections); same seed, same bytes.
    name : str
        Sequence name; empty: ``EGO-<motion with dashes>-<seed>``.
    num_frames, width, height : int
    frame_rate : float
        25-30 FPS is what the MOT17 moving cameras film at; any positive rate is accepted.
    num_people : int
        People in the world (for ``turning`` spread all around the robot, so about a fifth are in view).
    horizontal_fov_deg : float
    camera_height : float
        Metres above the ground.
    walking_speed : (float, float)
        Range of the people's speeds, m/s (0, 0: everyone stands still).
    noise : DetectionNoise
    """

    motion: str = "driving_forward"
    seed: int = 0
    name: str = ""
    num_frames: int = 300
    width: int = 1920
    height: int = 1080
    frame_rate: float = 30.0
    num_people: int = 30
    horizontal_fov_deg: float = 70.0
    camera_height: float = 1.3
    walking_speed: tuple[float, float] = (0.3, 1.8)
    noise: DetectionNoise = field(default_factory=DetectionNoise)

    def __post_init__(self) -> None:
        owner = "EgoMotionConfig"
        if self.motion not in EGO_MOTIONS:
            raise ValueError(f"EgoMotionConfig.motion: unknown {self.motion!r}; choose from {list(EGO_MOTIONS)}")
        if not self.name:
            object.__setattr__(self, "name", f"EGO-{self.motion.replace('_', '-')}-{self.seed}")
        if not SEQUENCE_NAME.match(self.name):
            raise ValueError(f"EgoMotionConfig.name must be a plain folder name, got {self.name!r}")
        object.__setattr__(self, "walking_speed", tuple(float(v) for v in self.walking_speed))
        if len(self.walking_speed) != 2 or not 0.0 <= self.walking_speed[0] <= self.walking_speed[1] <= 5.0:
            raise ValueError(f"EgoMotionConfig.walking_speed must be (low, high) m/s with 0 <= low <= high <= 5, "
                             f"got {self.walking_speed}")
        check_range(owner, "seed", self.seed, low=0, high=2 ** 63, high_open=True, integer=True)
        check_range(owner, "num_frames", self.num_frames, low=2, high=100_000, integer=True)
        check_range(owner, "width", self.width, low=160, high=8192, integer=True, unit=" pixels")
        check_range(owner, "height", self.height, low=120, high=8192, integer=True, unit=" pixels")
        check_range(owner, "frame_rate", self.frame_rate, low=1.0, high=1000.0)
        check_range(owner, "num_people", self.num_people, low=0, high=1000, integer=True)
        check_range(owner, "horizontal_fov_deg", self.horizontal_fov_deg, low=10.0, high=150.0)
        check_range(owner, "camera_height", self.camera_height, low=0.1, high=20.0)

    @property
    def focal(self) -> float:
        """Focal length in pixels (square pixels)."""
        return 0.5 * self.width / math.tan(math.radians(0.5 * self.horizontal_fov_deg))


@dataclass(frozen=True)
class CameraPath:
    """Per frame, the camera's pose: world point ``p`` is at camera coordinates ``rotations[k] @ (p - positions[k])``.

    World: x right, y up, z ahead at frame 1, ground at y = 0. Camera: x right, y down, z along the optical axis.

    Attributes
    ----------
    rotations : (F, 3, 3) world-to-camera rotations
    positions : (F, 3) camera centres in the world, metres
    yaw, pitch : (F,) radians (pitch > 0 looks down)
    """

    rotations: np.ndarray
    positions: np.ndarray
    yaw: np.ndarray
    pitch: np.ndarray


@dataclass(frozen=True)
class EgoMotionScene:
    """A generated scene in memory.

    Attributes
    ----------
    config : EgoMotionConfig
    camera : CameraPath
    feet : (F, P, 2) every person's foot point (world x, z) per frame
    heights : (P,) body heights, metres
    gt : (G, 9) MOTChallenge ground truth rows (frame, id, x, y, w, h, 1, 1, visibility), frames from 1
    detections : (D, 7) detection rows (frame, -1, x, y, w, h, score)
    """

    config: EgoMotionConfig
    camera: CameraPath
    feet: np.ndarray
    heights: np.ndarray
    gt: np.ndarray
    detections: np.ndarray


def rotation_world_to_camera(yaw: float, pitch: float, roll: float = 0.0) -> np.ndarray:
    """Return the (3, 3) rotation taking world vectors to camera coordinates (yaw about up, then pitch, roll)."""
    c, s = math.cos(yaw), math.sin(yaw)
    base = np.array([[c, 0.0, -s], [0.0, -1.0, 0.0], [s, 0.0, c]])  # rows: right, down, forward
    cp, sp = math.cos(pitch), math.sin(pitch)
    tilt = np.array([[1.0, 0.0, 0.0], [0.0, cp, -sp], [0.0, sp, cp]])
    cr, sr = math.cos(roll), math.sin(roll)
    spin = np.array([[cr, -sr, 0.0], [sr, cr, 0.0], [0.0, 0.0, 1.0]])
    return spin @ tilt @ base


def person_box_tlwh(config: EgoMotionConfig, rotation: np.ndarray, position: np.ndarray, foot_xz: np.ndarray,
                    height: float) -> np.ndarray | None:
    """Return the image box (4,) tlwh of a person's body cuboid, or None when part of it is behind the near plane.

    Parameters
    ----------
    rotation : (3, 3) world-to-camera; position : (3,) camera centre
    foot_xz : (2,) the person's foot point on the ground; height : metres
    """
    dx = np.array([-1, -1, 1, 1, -1, -1, 1, 1]) * BODY_HALF_WIDTH
    dz = np.array([-1, 1, -1, 1, -1, 1, -1, 1]) * BODY_HALF_DEPTH
    corners = np.stack([foot_xz[0] + dx, np.repeat([0.0, height], 4), foot_xz[1] + dz], axis=1)
    camera = (corners - position) @ rotation.T
    if camera[:, 2].min() < NEAR_PLANE:
        return None
    u = config.focal * camera[:, 0] / camera[:, 2] + 0.5 * config.width
    v = config.focal * camera[:, 1] / camera[:, 2] + 0.5 * config.height
    return np.array([u.min(), v.min(), u.max() - u.min(), v.max() - v.min()])


def camera_path(config: EgoMotionConfig) -> CameraPath:
    """Return the camera's pose per frame for ``config.motion`` (seeded by ``config.seed``)."""
    rng = np.random.default_rng([config.seed, 11])
    n, dt = config.num_frames, 1.0 / config.frame_rate
    t = np.arange(n) * dt
    yaw, pitch, roll = np.zeros(n), np.full(n, math.radians(4.0)), np.zeros(n)
    positions = np.zeros((n, 3))
    positions[:, 1] = config.camera_height
    if config.motion == "driving_forward":
        mean_speed = rng.uniform(1.2, 2.2)
        speed = mean_speed * (1.0 + 0.5 * np.sin(2 * math.pi * t / rng.uniform(4.0, 8.0) + rng.uniform(0, 6.3)))
        positions[:, 2] = np.concatenate([[0.0], np.cumsum(speed[:-1] * dt)])
        pitch += math.radians(0.3) * np.sin(2 * math.pi * 2.0 * t)  # the chassis rocking over the floor
    elif config.motion == "turning":
        angles: list[float] = []
        heading = 0.0
        while len(angles) < n:
            angles += [heading] * int(rng.integers(int(0.4 * config.frame_rate), int(1.5 * config.frame_rate)))
            turn = math.radians(rng.uniform(60.0, 150.0)) * (1 if rng.random() < 0.5 else -1)
            peak = math.radians(rng.uniform(60.0, 120.0))  # rad/s at mid-turn
            frames = max(3, int(math.ceil(0.5 * math.pi * abs(turn) / peak * config.frame_rate)))
            angles += [heading + turn * 0.5 * (1 - math.cos(math.pi * k / frames)) for k in range(1, frames + 1)]
            heading += turn
        yaw = np.array(angles[:n])
    else:
        for angles, scale in ((yaw, 1.0), (pitch, 0.6)):
            for _ in range(3):
                angles += scale * math.radians(rng.uniform(0.1, 0.3)) * np.sin(
                    2 * math.pi * rng.uniform(4.0, 10.0) * t + rng.uniform(0, 2 * math.pi))
            angles += scale * math.radians(0.1) * rng.normal(size=n)
        roll += math.radians(0.2) * rng.normal(size=n)
    rotations = np.stack([rotation_world_to_camera(a, b, c) for a, b, c in zip(yaw, pitch, roll)])
    return CameraPath(rotations, positions, yaw, pitch)


def _people(config: EgoMotionConfig, camera: CameraPath) -> tuple[np.ndarray, np.ndarray]:
    """Return every person's foot point per frame (F, P, 2) and their heights (P,)."""
    rng = np.random.default_rng([config.seed, 12])
    p, n = config.num_people, config.num_frames
    if config.motion == "turning":  # all around the robot
        bearing, distance = rng.uniform(-math.pi, math.pi, p), rng.uniform(3.0, 18.0, p)
        start = np.stack([distance * np.sin(bearing), distance * np.cos(bearing)], axis=1)
    elif config.motion == "driving_forward":  # ahead, beyond where the robot will be at the end
        travelled = float(camera.positions[-1, 2])
        start = np.stack([rng.uniform(-10.0, 10.0, p), rng.uniform(4.0, 30.0 + travelled, p)], axis=1)
    else:
        start = np.stack([rng.uniform(-8.0, 8.0, p), rng.uniform(3.0, 22.0, p)], axis=1)
    speed = rng.uniform(*config.walking_speed, p) * (rng.random(p) > 0.15)  # some stand still
    heading = rng.uniform(-math.pi, math.pi, p)
    velocity = np.stack([speed * np.cos(heading), speed * np.sin(heading)], axis=1)
    t = np.arange(n)[:, None, None] / config.frame_rate
    heights = rng.uniform(1.5, 1.9, p)
    return start[None] + velocity[None] * t, heights


def _visibility(boxes: np.ndarray, depths: np.ndarray, width: int, height: int) -> np.ndarray:
    """Fraction of each (N, 4) tlwh box in the image and not hidden by a nearer box (a 12 x 24 point sample)."""
    fx, fy = (np.arange(12) + 0.5) / 12, (np.arange(24) + 0.5) / 24
    visible = np.empty(len(boxes))
    for i, (x, y, w, h) in enumerate(boxes):
        px = (x + fx[None, :] * w).repeat(len(fy), 0).ravel()
        py = (y + fy[:, None] * h).repeat(len(fx), 1).ravel()
        seen = (px >= 0) & (px < width) & (py >= 0) & (py < height)
        for j in np.flatnonzero(depths < depths[i]):
            bx, by, bw, bh = boxes[j]
            seen &= ~((px >= bx) & (px < bx + bw) & (py >= by) & (py < by + bh))
        visible[i] = seen.mean()
    return visible


def noisy_detections(rng: np.random.Generator, noise: DetectionNoise, boxes_tlwh: np.ndarray,
                     visibility: np.ndarray, width: int, height: int) -> np.ndarray:
    """Return one frame's detections (D, 5): x, y, w, h, score, clipped to the image.

    Parameters
    ----------
    rng : the scene's detection generator (every person draws the same numbers whether detected or not)
    boxes_tlwh : (N, 4) ground truth; visibility : (N,) in [0, 1]
    """
    count = len(boxes_tlwh)
    miss_draw, jitter, score_draw = rng.random(count), rng.normal(size=(count, 4)), np.abs(rng.normal(size=count))
    boxes = np.asarray(boxes_tlwh, dtype=float).reshape(-1, 4)
    small = np.clip(1.0 - boxes[:, 3] / max(noise.small_height, 1e-9), 0.0, 1.0)
    seen = 1.0 / (1.0 + np.exp(-(visibility - noise.half_visibility) / noise.visibility_width))
    detected = (1.0 - noise.miss_rate) * seen * (1.0 - noise.small_miss * small)
    keep = (visibility >= noise.min_visibility) & (miss_draw < detected)
    spread = np.array([noise.centre_noise_x, noise.centre_noise_y])
    centre = boxes[:, :2] + boxes[:, 2:] / 2 + jitter[:, :2] * spread * boxes[:, 2:]
    size = boxes[:, 2:] * np.exp(jitter[:, 2:] * noise.size_noise)
    score = 1.0 - noise.score_noise * score_draw - noise.occlusion_score_drop * np.maximum(0.0, 0.7 - visibility)
    found = np.column_stack([centre - size / 2, size, np.clip(score, 0.05, 1.0)])[keep]
    fp_count = rng.poisson(noise.false_positives)
    fp_height = rng.uniform(0.04, 0.3, fp_count) * height
    fp_width = fp_height * rng.uniform(0.3, 0.5, fp_count)
    fp = np.column_stack([rng.uniform(0, 1, fp_count) * (width - fp_width), rng.uniform(0, 1, fp_count)
                          * (height - fp_height), fp_width, fp_height, 0.05 + 0.9 * rng.random(fp_count) ** 1.5])
    found = np.vstack([found, fp])
    x0, y0 = np.clip(found[:, 0], 0, width), np.clip(found[:, 1], 0, height)
    x1 = np.clip(found[:, 0] + found[:, 2], 0, width)
    y1 = np.clip(found[:, 1] + found[:, 3], 0, height)
    found = np.column_stack([x0, y0, x1 - x0, y1 - y0, found[:, 4]])
    return found[(found[:, 2] >= 2.0) & (found[:, 3] >= 2.0)]


def ego_motion_scene(config: EgoMotionConfig) -> EgoMotionScene:
    """Generate the scene of ``config`` in memory (see the module docstring)."""
    camera = camera_path(config)
    feet, heights = _people(config, camera)
    det_rng = np.random.default_rng([config.seed, 13])
    gt_rows, det_rows = [], []
    for k in range(config.num_frames):
        ids, boxes, depths = [], [], []
        for person in range(config.num_people):
            box = person_box_tlwh(config, camera.rotations[k], camera.positions[k], feet[k, person], heights[person])
            if box is None or box[3] < MIN_GT_HEIGHT:
                continue
            if box[0] + box[2] <= 0 or box[1] + box[3] <= 0 or box[0] >= config.width or box[1] >= config.height:
                continue
            foot = np.array([feet[k, person, 0], 0.0, feet[k, person, 1]])
            ids.append(person + 1)
            boxes.append(box)
            depths.append(float((camera.rotations[k] @ (foot - camera.positions[k]))[2]))
        boxes_array = np.array(boxes).reshape(-1, 4)
        visibility = _visibility(boxes_array, np.array(depths), config.width, config.height)
        frame = k + 1
        gt_rows += [[frame, i, *b, 1, 1, v] for i, b, v in zip(ids, boxes_array, visibility)]
        found = noisy_detections(det_rng, config.noise, boxes_array, visibility, config.width, config.height)
        det_rows += [[frame, -1, *row] for row in found]
    return EgoMotionScene(config, camera, feet, heights, np.array(gt_rows).reshape(-1, 9),
                          np.array(det_rows).reshape(-1, 7))


def write_ego_motion(scene: EgoMotionScene, out_dir: os.PathLike | str) -> Path:
    """Write ``scene`` as a MOTChallenge sequence ``out_dir/<name>`` (seqinfo, gt, det, ego_motion.json); return it.

    No ``img1/``: the sequence is for the detections-only route. An existing sequence of the same
    name is overwritten file by file (each written atomically).
    """
    config = scene.config
    root = Path(out_dir) / config.name
    if root.exists() and not root.is_dir():
        raise ValueError(f"ego-motion output {root}: exists and is not a folder")
    gt = "".join(f"{int(r[0])},{int(r[1])},{r[2]:.2f},{r[3]:.2f},{r[4]:.2f},{r[5]:.2f},1,1,{r[8]:.3f}\n"
                 for r in scene.gt)
    det = "".join(f"{int(r[0])},-1,{r[2]:.2f},{r[3]:.2f},{r[4]:.2f},{r[5]:.2f},{r[6]:.3f}\n" for r in scene.detections)
    atomic_write_text(root / "gt" / "gt.txt", gt)
    atomic_write_text(root / "det" / "det.txt", det)
    write_seqinfo(root / "seqinfo.ini", SequenceInfo(name=config.name, frame_rate=config.frame_rate,
                                                     length=config.num_frames, width=config.width,
                                                     height=config.height))
    atomic_write_text(root / "ego_motion.json", json.dumps(asdict(config), indent=2, sort_keys=True) + "\n")
    return root


def generate_ego_motion(config: EgoMotionConfig, out_dir: os.PathLike | str) -> Path:
    """Generate and write the scene of ``config`` (see :func:`write_ego_motion`); return its folder."""
    return write_ego_motion(ego_motion_scene(config), out_dir)

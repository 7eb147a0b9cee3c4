# SPDX-License-Identifier: Apache-2.0
"""Deterministic synthetic pedestrian scenes in the MOTChallenge layout: the package's default data.

Pedestrian-like articulated sprites (head, torso with a per-person pattern, swinging arms and
legs) walk over a textured background. Switchable scenarios reproduce the paper's hard cases:

``person_occlusion``  two people cross, one fully hiding the other for a while
``occluder``          a static post hides everyone who walks behind it
``appear_disappear``  a person pops up mid-frame and vanishes later, without entering or leaving
``illumination``      global brightness drifts and flashes
``shake``             camera shake: the whole frame (and the ground truth) jitters
``scale_rotation``    a person walks towards the camera, growing, while leaning (rotating)
``moving_camera``     opt-in (not in the defaults): the camera is a walking robot's, a moving window over
                      a wider world that pans fast, zooms and bounces with its steps; ground truth and
                      detections are in the moving camera's pixels

The robot motions of issue 23 (driving forward, turning on the spot, pan/tilt shake, at 25-30 FPS, with
FRCNN-like detections and no images) are :mod:`.ego_motion`'s scenes (:data:`EGO_MOTIONS`, re-exported here):
a pinhole camera over a ground plane rather than a window over a flat world, for detections-only tracking.

Ground truth is exact (boxes of the full sprite, visibility from the rendered depth order); the
detections (``det/det.txt``) are derived from it with configurable noise, misses and false
positives. The same configuration and seed give the same bytes.
"""

from __future__ import annotations

import json
import math
import os
import re
import shutil
import tempfile
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import cv2
import numpy as np

from ..validation import check_range
from .ego_motion import EGO_MOTIONS, EgoMotionConfig, generate_ego_motion  # noqa: F401  (the robot motions)
from .mot import SEQUENCE_NAME, SequenceInfo, atomic_write_text, write_seqinfo

SCENARIOS = ("person_occlusion", "occluder", "appear_disappear", "illumination", "shake", "scale_rotation")
#: Upper bounds of the size parameters: a scene stays something a laptop renders in minutes.
MAX_FRAMES = 100_000
MAX_SIDE = 4096
MAX_WALKERS = 500
MAX_FALSE_POSITIVES = 100.0
#: Scenarios only generated when named (the default scenes, and their bytes, do not include them).
OPT_IN_SCENARIOS = ("moving_camera",)


@dataclass(frozen=True)
class SynthConfig:
    """Parameters of a synthetic scene.

    Attributes
    ----------
    name : str
        Sequence name (folder name and ``seqinfo.ini`` name).
    seed : int
        Seed of every random choice; same seed, same bytes.
    num_frames, width, height : int
    frame_rate : float
    num_walkers : int
        People walking across the scene besides the scenario actors.
    scenarios : tuple of str
        Any of :data:`SCENARIOS` (the default: all of them) and :data:`OPT_IN_SCENARIOS`.
    det_position_noise : float
        Standard deviation of detection box jitter, as a fraction of box height.
    det_miss_rate : float
        Probability that a sufficiently visible person gets no detection in a frame.
    det_false_positives : float
        Mean number of false-positive detections per frame (Poisson).
    det_min_visibility : float
        People less visible than this are never detected; between it and 0.5 they get low scores.
    jpeg_quality : int
    """

    name: str = "SYNTH-01"
    seed: int = 0
    num_frames: int = 150
    width: int = 640
    height: int = 480
    frame_rate: float = 25.0
    num_walkers: int = 5
    scenarios: tuple[str, ...] = SCENARIOS
    det_position_noise: float = 0.03
    det_miss_rate: float = 0.05
    det_false_positives: float = 0.3
    det_min_visibility: float = 0.25
    jpeg_quality: int = 90

    def __post_init__(self) -> None:
        object.__setattr__(self, "scenarios", tuple(self.scenarios))
        owner = "SynthConfig"
        if not isinstance(self.name, str) or not SEQUENCE_NAME.match(self.name):
            raise ValueError(f"SynthConfig.name must be a plain folder name (letters, digits, '._+-'), "
                             f"got {self.name!r}")
        unknown = [s for s in self.scenarios if s not in SCENARIOS + OPT_IN_SCENARIOS]
        if unknown:
            raise ValueError(f"SynthConfig.scenarios: unknown {unknown}; "
                             f"choose from {list(SCENARIOS + OPT_IN_SCENARIOS)}")
        check_range(owner, "seed", self.seed, low=0, high=2 ** 63, high_open=True, integer=True)
        check_range(owner, "num_frames", self.num_frames, low=1, high=MAX_FRAMES, integer=True)
        check_range(owner, "width", self.width, low=160, high=MAX_SIDE, integer=True, unit=" pixels")
        check_range(owner, "height", self.height, low=120, high=MAX_SIDE, integer=True, unit=" pixels")
        check_range(owner, "num_walkers", self.num_walkers, low=0, high=MAX_WALKERS, integer=True)
        check_range(owner, "frame_rate", self.frame_rate, low=0.01, high=1000.0)
        for name in ("det_miss_rate", "det_min_visibility"):
            check_range(owner, name, getattr(self, name), low=0.0, high=1.0)
        check_range(owner, "det_position_noise", self.det_position_noise, low=0.0)
        check_range(owner, "det_false_positives", self.det_false_positives, low=0.0, high=MAX_FALSE_POSITIVES)
        check_range(owner, "jpeg_quality", self.jpeg_quality, low=1, high=100, integer=True)


#: People's heights, as fractions of the frame height: every person is ``PERSON_HEIGHT`` times one of these factors
#: (a walker's drawn uniformly from ``WALKER_HEIGHTS``; the two who cross; the one behind the post; the one who
#: walks towards the camera, growing from the first to the second of ``GROWING_HEIGHTS``, to at most
#: ``MAX_PERSON_HEIGHT`` of the frame height); the one who appears and vanishes is ``PERSON_HEIGHT`` tall.
PERSON_HEIGHT = 0.3
WALKER_HEIGHTS = (0.75, 1.25)
CROSSING_HEIGHTS = (0.85, 1.2)
OCCLUDED_HEIGHT = 0.9
GROWING_HEIGHTS = (0.6, 1.8)
MAX_PERSON_HEIGHT = 0.85


def person_heights(config: SynthConfig) -> tuple[float, float]:
    """(smallest, largest) height a person of ``config``'s scene can have, as fractions of the frame height.

    From the scene's design (the constants above, whatever the seed), for what a detector need search
    (``DetectorConfig.min_object_height`` / ``max_object_height``). A person's box is the whole sprite, a
    few pixels taller when they lean. ``moving_camera`` zooms: (0, 0), no bound.
    """
    if "moving_camera" in config.scenarios:
        return 0.0, 0.0
    by_scenario = {"person_occlusion": CROSSING_HEIGHTS, "occluder": (OCCLUDED_HEIGHT,), "appear_disappear": (1.0,),
                   "scale_rotation": (GROWING_HEIGHTS[0], min(GROWING_HEIGHTS[1], MAX_PERSON_HEIGHT / PERSON_HEIGHT))}
    factors = list(WALKER_HEIGHTS) if config.num_walkers else []
    for name in config.scenarios:
        factors += by_scenario.get(name, ())
    return (0.0, 0.0) if not factors else (PERSON_HEIGHT * min(factors), PERSON_HEIGHT * max(factors))


@dataclass
class _Actor:
    """One person: appearance plus a trajectory sampled per frame."""

    track_id: int
    shirt: tuple[int, int, int]
    trousers: tuple[int, int, int]
    skin: tuple[int, int, int]
    stripe: tuple[int, int, int]
    stripe_count: int
    first_frame: int
    last_frame: int
    foot_x0: float
    foot_y0: float
    velocity_x: float
    velocity_y: float
    height0: float
    height_rate: float = 0.0
    lean_amplitude_deg: float = 0.0
    phase: float = 0.0
    extras: dict = field(default_factory=dict)

    def pose(self, frame: int) -> tuple[float, float, float, float]:
        """Foot x, foot y, height, lean angle (degrees) at ``frame``."""
        t = frame - self.first_frame
        height = self.height0 * (1.0 + self.height_rate) ** t
        lean = self.lean_amplitude_deg * math.sin(t / 12.0)
        return self.foot_x0 + self.velocity_x * t, self.foot_y0 + self.velocity_y * t, height, lean


def _random_color(rng: np.random.Generator) -> tuple[int, int, int]:
    hue = int(rng.integers(0, 180))
    saturation = int(rng.integers(120, 256))
    value = int(rng.integers(90, 256))
    bgr = cv2.cvtColor(np.uint8([[[hue, saturation, value]]]), cv2.COLOR_HSV2BGR)[0, 0]
    return int(bgr[0]), int(bgr[1]), int(bgr[2])


def _new_actor(rng: np.random.Generator, track_id: int, **trajectory) -> _Actor:
    skin_tone = int(rng.integers(60, 200))
    return _Actor(track_id=track_id, shirt=_random_color(rng), trousers=_random_color(rng),
                  skin=(max(0, skin_tone - 40), max(0, skin_tone - 10), min(255, skin_tone + 40)),
                  stripe=_random_color(rng), stripe_count=int(rng.integers(0, 4)),
                  phase=float(rng.uniform(0, 2 * math.pi)), **trajectory)


def _plan_actors(config: SynthConfig, rng: np.random.Generator) -> tuple[list[_Actor], dict]:
    w, h, n = config.width, config.height, config.num_frames
    actors: list[_Actor] = []
    scene: dict = {}
    next_id = 1
    base_height = h * PERSON_HEIGHT

    def add(**trajectory) -> _Actor:
        nonlocal next_id
        actor = _new_actor(rng, next_id, **trajectory)
        next_id += 1
        actors.append(actor)
        return actor

    for _ in range(config.num_walkers):
        height = base_height * rng.uniform(*WALKER_HEIGHTS)
        direction = 1 if rng.random() < 0.5 else -1
        speed = rng.uniform(1.0, 3.0) * w / 640.0
        first = int(rng.integers(1, max(2, n // 2)))
        start_x = -0.2 * height if direction > 0 else w + 0.2 * height
        foot_y = rng.uniform(0.55, 0.95) * h
        add(first_frame=first, last_frame=n, foot_x0=start_x, foot_y0=foot_y,
            velocity_x=direction * speed, velocity_y=rng.uniform(-0.2, 0.2), height0=height)

    if "person_occlusion" in config.scenarios:
        # Two people cross at mid-frame; the nearer (lower, larger) one fully hides the other.
        meet_frame = n // 2
        speed = 2.0 * w / 640.0
        lane = 0.7 * h
        for direction, dy, scale in ((1, 0.0, CROSSING_HEIGHTS[0]), (-1, 8.0, CROSSING_HEIGHTS[1])):
            x_meet = 0.5 * w
            add(first_frame=1, last_frame=n, foot_x0=x_meet - direction * speed * (meet_frame - 1),
                foot_y0=lane + dy, velocity_x=direction * speed, velocity_y=0.0, height0=base_height * scale)

    if "occluder" in config.scenarios:
        post_width = int(0.09 * w)
        post_x = int(0.25 * w)
        scene["post"] = (post_x, 0, post_width, h)
        add(first_frame=1, last_frame=n, foot_x0=post_x - 0.6 * base_height, foot_y0=0.62 * h,
            velocity_x=1.5 * w / 640.0, velocity_y=0.0, height0=base_height * OCCLUDED_HEIGHT)

    if "appear_disappear" in config.scenarios:
        add(first_frame=max(1, n // 4), last_frame=max(1, 3 * n // 4), foot_x0=0.78 * w, foot_y0=0.6 * h,
            velocity_x=0.3, velocity_y=0.0, height0=base_height)

    if "scale_rotation" in config.scenarios:
        start_height = base_height * GROWING_HEIGHTS[0]
        end_height = min(base_height * GROWING_HEIGHTS[1], MAX_PERSON_HEIGHT * h)
        rate = (end_height / start_height) ** (1.0 / max(1, n - 1)) - 1.0
        add(first_frame=1, last_frame=n, foot_x0=0.62 * w, foot_y0=0.45 * h,
            velocity_x=-0.2, velocity_y=(0.97 * h - 0.45 * h) / max(1, n - 1),
            height0=start_height, height_rate=rate, lean_amplitude_deg=12.0)
    return actors, scene


def _background(config: SynthConfig, rng: np.random.Generator) -> np.ndarray:
    w, h = config.width, config.height
    low = rng.uniform(60, 200, size=(6, 8, 3)).astype(np.float32)
    image = cv2.resize(low, (w, h), interpolation=cv2.INTER_CUBIC)
    horizon = int(0.4 * h)
    image[horizon:] *= np.linspace(0.8, 1.1, h - horizon, dtype=np.float32)[:, None, None]
    for _ in range(10):  # buildings and benches: edges for the appearance models to see
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, horizon))
        x1, y1 = x0 + int(rng.integers(20, w // 4)), y0 + int(rng.integers(20, horizon))
        color = tuple(float(c) for c in rng.uniform(40, 220, size=3))
        cv2.rectangle(image, (x0, y0), (x1, y1), color, thickness=-1)
    image += rng.normal(0, 6, size=image.shape).astype(np.float32)
    return np.clip(image, 0, 255).astype(np.uint8)


def _render_sprite(actor: _Actor, height: float, lean_deg: float, walk_phase: float
                   ) -> tuple[np.ndarray, np.ndarray, tuple[float, float]]:
    """Draw a person in a local patch: (bgr patch, mask, foot point in patch coordinates)."""
    size = int(math.ceil(height * 1.3)) + 4
    patch = np.zeros((size, size, 3), np.uint8)
    mask = np.zeros((size, size), np.uint8)
    cx, foot = size / 2.0, size / 2.0 + height / 2.0
    top = foot - height
    u = height / 100.0  # body unit: the sprite is 100 units tall

    def pt(x: float, y: float) -> tuple[int, int]:
        return int(round(cx + x * u)), int(round(top + y * u))

    thick_leg = max(1, int(round(9 * u)))
    thick_arm = max(1, int(round(6 * u)))
    swing = math.sin(walk_phase)
    for layer, color_of in ((patch, None), (mask, 255)):
        def color(c):
            return color_of if color_of is not None else c
        # legs (trousers) from hip to feet, swinging
        for side in (-1, 1):
            foot_x = side * 3 + 14 * swing * side
            cv2.line(layer, pt(side * 5, 52), pt(foot_x, 98), color(actor.trousers), thick_leg)
        # torso
        torso = np.array([pt(-12, 20), pt(12, 20), pt(10, 55), pt(-10, 55)], np.int32)
        cv2.fillConvexPoly(layer, torso, color(actor.shirt))
        # arms
        for side in (-1, 1):
            cv2.line(layer, pt(side * 12, 22), pt(side * 15 - 10 * swing * side, 52), color(actor.shirt),
                     thick_arm)
            cv2.circle(layer, pt(side * 15 - 10 * swing * side, 53), max(1, int(3 * u)), color(actor.skin), -1)
        # head
        cv2.circle(layer, pt(0, 10), max(1, int(round(9 * u))), color(actor.skin), -1)
    for k in range(actor.stripe_count):  # the shirt pattern that tells people apart
        y = 26 + k * 9
        cv2.line(patch, pt(-11, y), pt(11, y), actor.stripe, max(1, int(round(3 * u))))
    cv2.circle(patch, pt(0, 5), max(1, int(round(7 * u))), (30, 30, 40), -1)  # hair
    if abs(lean_deg) > 1e-3:
        rotation = cv2.getRotationMatrix2D((cx, foot), lean_deg, 1.0)
        patch = cv2.warpAffine(patch, rotation, (size, size), flags=cv2.INTER_LINEAR)
        mask = cv2.warpAffine(mask, rotation, (size, size), flags=cv2.INTER_NEAREST)
    return patch, mask, (cx, foot)


def _composite(frame: np.ndarray, owner: np.ndarray, patch: np.ndarray, mask: np.ndarray,
               origin_x: int, origin_y: int, owner_id: int) -> None:
    h, w = frame.shape[:2]
    ph, pw = mask.shape
    x0, y0 = max(0, origin_x), max(0, origin_y)
    x1, y1 = min(w, origin_x + pw), min(h, origin_y + ph)
    if x1 <= x0 or y1 <= y0:
        return
    local = mask[y0 - origin_y:y1 - origin_y, x0 - origin_x:x1 - origin_x] > 0
    frame[y0:y1, x0:x1][local] = patch[y0 - origin_y:y1 - origin_y, x0 - origin_x:x1 - origin_x][local]
    owner[y0:y1, x0:x1][local] = owner_id


#: The moving camera's world, in frame widths and heights.
WORLD_SIZE = (2.5, 1.25)


def _world(config: SynthConfig) -> SynthConfig:
    """Return the scene the camera films: ``config`` itself for a still camera, a wider one for ``moving_camera``."""
    if "moving_camera" not in config.scenarios:
        return config
    if WORLD_SIZE[0] * config.width > MAX_SIDE or WORLD_SIZE[1] * config.height > MAX_SIDE:
        raise ValueError(f"SynthConfig.width/height: moving_camera films a world {WORLD_SIZE[0]:g} x "
                         f"{WORLD_SIZE[1]:g} frames large, at most {MAX_SIDE} pixels a side; "
                         f"{config.width}x{config.height} is too large for it")
    return replace(config, width=int(round(WORLD_SIZE[0] * config.width)),
                   height=int(round(WORLD_SIZE[1] * config.height)), num_walkers=0)


def _world_walkers(config: SynthConfig, world: SynthConfig, first_id: int) -> list[_Actor]:
    """Place ``config.num_walkers`` people somewhere in the wider world at the first frame, walking either way."""
    rng = np.random.default_rng([config.seed, 5])
    actors = []
    for k in range(config.num_walkers):
        height = 0.3 * world.height * rng.uniform(0.75, 1.25)
        direction = 1 if rng.random() < 0.5 else -1
        actors.append(_new_actor(rng, first_id + k, first_frame=1, last_frame=config.num_frames,
                                 foot_x0=rng.uniform(0.05, 0.95) * world.width,
                                 foot_y0=rng.uniform(0.6, 0.95) * world.height,
                                 velocity_x=direction * rng.uniform(0.8, 2.5), velocity_y=rng.uniform(-0.2, 0.2),
                                 height0=height))
    return actors


def _textured(background: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Add facades, windows and paving to a world background: corners everywhere, as in a street."""
    image = background.copy()
    h, w = image.shape[:2]
    for _ in range(int(w * h / 4000)):
        x0, y0 = int(rng.integers(0, w)), int(rng.integers(0, h))
        side = int(rng.integers(6, 40))
        x1, y1 = x0 + side, y0 + int(side * rng.uniform(0.4, 2.5))
        color = tuple(int(c) for c in rng.integers(20, 236, size=3))
        cv2.rectangle(image, (x0, y0), (x1, y1), color, thickness=-1 if rng.random() < 0.7 else 2)
    return image


def _camera_path(config: SynthConfig, world: SynthConfig) -> list[np.ndarray]:
    """Per frame, the (2, 3) world-to-image affine of a walking robot's camera.

    The robot looks around: it holds its view, then turns fast to another part of the world
    (an eased pan of 15-30 world pixels per frame at its peak); it zooms slowly in and out; each
    step bounces the view up and down and rolls it by up to a degree. The view never leaves the world.
    """
    rng = np.random.default_rng([config.seed, 3])
    n, w, h, ww, wh = config.num_frames, config.width, config.height, world.width, world.height
    t = np.arange(n, dtype=np.float64)
    zoom_base = h / (0.9 * wh)
    zoom = zoom_base * (1.08 + 0.08 * np.sin(2 * math.pi * t / 100.0 + rng.uniform(0, 2 * math.pi)))
    step = 12.0  # frames per step
    roll = np.deg2rad(1.0) * np.sin(math.pi * t / step)
    margin = 0.5 * h / zoom * np.sin(np.abs(roll)) + 0.5 * w / zoom * np.sin(np.abs(roll)) + 2.0
    half_w, half_h = 0.5 * w / zoom + margin, 0.5 * h / zoom + margin
    low, high = float(half_w.max()), float(ww - half_w.max())
    x = float(rng.uniform(low, high))
    pan: list[float] = []
    while len(pan) < n:
        pan += [x] * int(rng.integers(8, 25))
        side = high if x - low < high - x else low
        target = x + float(rng.uniform(0.5, 1.0)) * (side - x)
        duration = max(4, int(math.ceil(0.5 * math.pi * abs(target - x) / rng.uniform(15.0, 30.0))))
        pan += [x + (target - x) * 0.5 * (1 - math.cos(math.pi * k / duration)) for k in range(1, duration + 1)]
        x = target
    centre_x = np.clip(np.array(pan[:n]), half_w, ww - half_w)
    centre_y = np.clip(0.5 * wh + 8.0 * (np.abs(np.sin(math.pi * t / step)) - 0.5), half_h, wh - half_h)
    cameras = []
    for k in range(n):
        c, s = math.cos(roll[k]), math.sin(roll[k])
        linear = zoom[k] * np.array([[c, -s], [s, c]])
        offset = np.array([(w - 1) / 2.0, (h - 1) / 2.0]) - linear @ np.array([centre_x[k], centre_y[k]])
        cameras.append(np.hstack([linear, offset[:, None]]))
    return cameras


def _filmed_box(xs: np.ndarray, ys: np.ndarray, camera: np.ndarray) -> tuple[tuple[int, int, int, int], float]:
    """Return the image box (tlwh, whole pixels) of world pixels ``xs, ys`` through ``camera``, and their image area."""
    scale = math.sqrt(abs(np.linalg.det(camera[:, :2])))
    u = camera[0, 0] * xs + camera[0, 1] * ys + camera[0, 2]
    v = camera[1, 0] * xs + camera[1, 1] * ys + camera[1, 2]
    grow = 0.5 * scale - 0.5  # a world pixel covers scale x scale image pixels around its image
    left, top = int(round(u.min() - grow)), int(round(v.min() - grow))
    right, bottom = int(round(u.max() + grow)), int(round(v.max() + grow))
    return (left, top, right - left + 1, bottom - top + 1), float(len(xs)) * scale * scale


def generate(config: SynthConfig, out_dir: os.PathLike | str) -> Path:
    """Write a synthetic sequence to ``out_dir/config.name`` and return that folder.

    Writes ``seqinfo.ini``, ``img1/NNNNNN.jpg``, ``gt/gt.txt`` (9 columns, class 1, consider 1,
    visibility), ``det/det.txt`` (7 columns) and ``synth.json`` (the configuration).

    The sequence is written to a fresh folder beside ``out_dir/config.name`` and swapped in at the end, so an
    earlier output is replaced whole (never old and new frames mixed) and an interrupted run leaves the old
    one. A non-empty folder that is not an earlier synth output of the same name is refused (``ValueError``).
    """
    root = Path(out_dir) / config.name
    _check_replaceable(root, config.name)
    root.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{config.name}.", suffix=".partial", dir=root.parent))
    try:
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(staging, 0o777 & ~umask)  # mkdtemp's folder is private; the sequence gets mkdir's mode
        _render(config, staging)
        _swap_in(staging, root, config.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return root


def _is_synth_output(root: Path, name: str) -> bool:
    try:
        return json.loads((root / "synth.json").read_text(encoding="utf-8")).get("name") == name
    except (OSError, ValueError, AttributeError):
        return False


#: What a rendered sequence holds (:func:`_render`): an earlier output may be replaced only if it holds nothing else.
_SYNTH_FILES = frozenset({"gt/gt.txt", "det/det.txt", "seqinfo.ini", "synth.json"})
_SYNTH_FOLDERS = frozenset({"img1", "gt", "det"})
_SYNTH_FRAME = re.compile(r"img1/\d{6}\.jpg")


def _foreign_entry(root: Path) -> Path | None:
    """Return the first entry under ``root`` that :func:`_render` does not write (None: all are its own)."""
    for entry in sorted(root.rglob("*")):
        relative = entry.relative_to(root).as_posix()
        if entry.is_symlink():
            return entry
        if entry.is_dir() and relative in _SYNTH_FOLDERS:
            continue
        if entry.is_file() and (relative in _SYNTH_FILES or _SYNTH_FRAME.fullmatch(relative)):
            continue
        return entry
    return None


def _check_replaceable(root: Path, name: str) -> None:
    if root.is_symlink() or (root.exists() and not root.is_dir()):
        raise ValueError(f"synth output {root}: exists and is not a folder")
    if root.is_dir() and any(root.iterdir()):
        if not _is_synth_output(root, name):
            raise ValueError(f"synth output {root}: folder is not empty and is not an earlier synth output of "
                             f"{name!r} (no synth.json naming it); choose another folder")
        foreign = _foreign_entry(root)
        if foreign is not None:  # replacing the folder would delete it
            raise ValueError(f"synth output {root}: an earlier synth output, but it holds {foreign}, which synth "
                             f"did not write; nothing was changed, move it out or choose another folder")


def _swap_in(staging: Path, root: Path, name: str) -> None:
    _check_replaceable(root, name)  # again: the folder may have changed during the render
    if root.exists():
        trash = Path(tempfile.mkdtemp(prefix=f".{name}.", suffix=".old", dir=root.parent))
        os.replace(root, trash / name)
        try:
            os.replace(staging, root)
        except BaseException:
            os.replace(trash / name, root)
            raise
        finally:
            shutil.rmtree(trash, ignore_errors=True)
    else:
        os.replace(staging, root)


def _render(config: SynthConfig, root: Path) -> None:
    """Write the scene of ``config`` into the (empty) folder ``root``."""
    rng = np.random.default_rng(config.seed)
    det_rng = np.random.default_rng([config.seed, 1])
    (root / "img1").mkdir(parents=True, exist_ok=True)
    world = _world(config)  # the scene the camera films: the frame itself unless the camera moves
    actors, scene = _plan_actors(world, rng)
    background = _background(world, rng)
    cameras = None
    if world is not config:
        actors += _world_walkers(config, world, len(actors) + 1)
        background = _textured(background, np.random.default_rng([config.seed, 4]))
        cameras = _camera_path(config, world)
    w, h = config.width, config.height
    gt_lines: list[str] = []
    det_lines: list[str] = []
    shake_rng = np.random.default_rng([config.seed, 2])

    for frame_index in range(1, config.num_frames + 1):
        frame = background.copy()
        owner = np.zeros(background.shape[:2], np.int32)
        placed = []
        visible_actors = [a for a in actors if a.first_frame <= frame_index <= a.last_frame]
        poses = {a.track_id: a.pose(frame_index) for a in visible_actors}
        for actor in sorted(visible_actors, key=lambda a: poses[a.track_id][1]):  # far (small y) first
            foot_x, foot_y, height, lean = poses[actor.track_id]
            walk_phase = actor.phase + 0.25 * (frame_index - actor.first_frame) * abs(actor.velocity_x) / 2.0
            patch, mask, (px, py) = _render_sprite(actor, height, lean, walk_phase)
            origin_x, origin_y = int(round(foot_x - px)), int(round(foot_y - py))
            ys, xs = np.nonzero(mask)
            if len(xs) == 0:
                continue
            box = (origin_x + xs.min(), origin_y + ys.min(), xs.max() - xs.min() + 1, ys.max() - ys.min() + 1)
            area = int(len(xs))
            if cameras is not None:
                box, area = _filmed_box(xs + origin_x, ys + origin_y, cameras[frame_index - 1])
            _composite(frame, owner, patch, mask, origin_x, origin_y, actor.track_id)
            placed.append((actor, box, area))
        if "post" in scene:
            x, y, pw, ph = scene["post"]
            cv2.rectangle(frame, (x, y), (x + pw - 1, y + ph - 1), (70, 80, 90), -1)
            cv2.rectangle(frame, (x + pw // 3, y), (x + pw // 3 + 2, y + ph - 1), (120, 130, 140), -1)
            owner[y:y + ph, x:x + pw] = 0
        if "illumination" in config.scenarios:
            gain = 1.0 + 0.35 * math.sin(2 * math.pi * frame_index / max(2, config.num_frames))
            if frame_index % 50 == 25:
                gain *= 1.5  # a flash
            frame = cv2.convertScaleAbs(frame, alpha=gain, beta=0)
        if cameras is not None:
            frame = cv2.warpAffine(frame, cameras[frame_index - 1], (w, h), flags=cv2.INTER_LINEAR,
                                   borderMode=cv2.BORDER_REFLECT)
            owner = cv2.warpAffine(owner.astype(np.float32), cameras[frame_index - 1], (w, h),
                                   flags=cv2.INTER_NEAREST, borderValue=0).astype(np.int32)
        shift_x = shift_y = 0
        if "shake" in config.scenarios:
            shift_x, shift_y = (int(v) for v in shake_rng.integers(-4, 5, size=2))
            matrix = np.float32([[1, 0, shift_x], [0, 1, shift_y]])
            frame = cv2.warpAffine(frame, matrix, (w, h), borderMode=cv2.BORDER_REFLECT)
            owner = cv2.warpAffine(owner.astype(np.float32), matrix, (w, h), flags=cv2.INTER_NEAREST,
                                   borderValue=0).astype(np.int32)
        visible_counts = np.bincount(owner.ravel(), minlength=max((a.track_id for a in actors), default=0) + 1)
        for actor, (bx, by, bw, bh), area in sorted(placed, key=lambda p: p[0].track_id):
            bx, by = bx + shift_x, by + shift_y
            if bx + bw <= 0 or by + bh <= 0 or bx >= w or by >= h:
                continue
            visibility = min(1.0, visible_counts[actor.track_id] / area)
            gt_lines.append(f"{frame_index},{actor.track_id},{bx},{by},{bw},{bh},1,1,{visibility:.3f}\n")
            det = _detect(det_rng, config, (bx, by, bw, bh), visibility)
            if det is not None:
                det_lines.append(f"{frame_index},-1,{det[0]:.1f},{det[1]:.1f},{det[2]:.1f},{det[3]:.1f},"
                                 f"{det[4]:.3f}\n")
        for _ in range(det_rng.poisson(config.det_false_positives)):
            fh = float(det_rng.uniform(0.15, 0.4) * h)
            fw = fh * float(det_rng.uniform(0.3, 0.5))
            fx, fy = float(det_rng.uniform(0, w - fw)), float(det_rng.uniform(0, h - fh))
            det_lines.append(f"{frame_index},-1,{fx:.1f},{fy:.1f},{fw:.1f},{fh:.1f},"
                             f"{float(det_rng.uniform(0.05, 0.65)):.3f}\n")
        path = root / "img1" / f"{frame_index:06d}.jpg"
        ok, encoded = cv2.imencode(".jpg", frame, [cv2.IMWRITE_JPEG_QUALITY, config.jpeg_quality])
        if not ok:
            raise RuntimeError(f"JPEG encoding failed for {path}")
        path.write_bytes(encoded.tobytes())

    atomic_write_text(root / "gt" / "gt.txt", "".join(gt_lines))
    atomic_write_text(root / "det" / "det.txt", "".join(det_lines))
    write_seqinfo(root / "seqinfo.ini", SequenceInfo(name=config.name, frame_rate=config.frame_rate,
                                                     length=config.num_frames, width=w, height=h))
    atomic_write_text(root / "synth.json", json.dumps(asdict(config), indent=2, sort_keys=True) + "\n")


def _detect(rng: np.random.Generator, config: SynthConfig, box: tuple[int, int, int, int],
            visibility: float) -> tuple[float, float, float, float, float] | None:
    # Draw every random number unconditionally so that one person's outcome never shifts another's.
    miss, noise, score_noise = rng.random(), rng.normal(0, 1, size=4), rng.normal(0, 0.08)
    if visibility < config.det_min_visibility or miss < config.det_miss_rate:
        return None
    bx, by, bw, bh = box
    sigma = config.det_position_noise * bh
    x = bx + noise[0] * sigma
    y = by + noise[1] * sigma
    width = max(2.0, bw * (1 + noise[2] * config.det_position_noise))
    height = max(2.0, bh * (1 + noise[3] * config.det_position_noise))
    if visibility < 0.5:
        score = 0.15 + 0.6 * (visibility - config.det_min_visibility) + score_noise
    else:
        score = 0.7 + 0.3 * visibility + score_noise
    return x, y, width, height, float(np.clip(score, 0.05, 1.0))

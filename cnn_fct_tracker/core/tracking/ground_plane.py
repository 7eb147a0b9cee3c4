# SPDX-License-Identifier: Apache-2.0
"""Ground-plane positions and velocities of tracked people from one calibrated camera.

A person's foot point (the bottom centre of the box) is undistorted, turned into a ray through
the camera centre and intersected with the ground, the plane z = 0 of the base frame. The
camera's intrinsics come from ``sensor_msgs/CameraInfo`` fields (:meth:`CameraIntrinsics.from_camera_info`,
so the core never sees a message) and its pose from :class:`MountingConfig`.

Uncertainty is propagated to first order with the exact Jacobian of the pixel-to-ground map: the
inverse of the ground-to-pixel Jacobian, which ``cv2.projectPoints`` gives analytically, distortion
included. The same Jacobian maps the foot point's image velocity to a ground velocity.

Frames (REP-103): the base frame has x forward, y left, z up; the camera optical frame has z
forward (along the optical axis), x right and y down in the image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from ..validation import check_range

#: CameraInfo distortion models handled, with the number of coefficients each takes ("": none).
DISTORTION_MODELS = {"": (0,), "plumb_bob": (5,), "rational_polynomial": (8,)}

#: base_R_optical of a camera with zero roll, pitch and yaw: optical z = base x, x = -y, y = -z.
_OPTICAL_IN_BODY = np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]])

#: A ground point whose reprojection misses its pixel by more than this did not come from a
#: converged undistortion (a pixel beyond where the distortion polynomial is one-to-one).
_REPROJECTION_TOLERANCE_PX = 0.05

#: tf2_echo prints 3 decimals by default: rotations that far from orthonormal are accepted and cleaned.
_ROTATION_TOLERANCE = 5e-3

_UNDISTORT_CRITERIA = (cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-14)


def _finite_vector(values: object, owner: str) -> np.ndarray:
    """Return ``values`` as a 1-D float array; ValueError naming ``owner`` when not numbers or not finite."""
    try:
        array = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{owner} must be a sequence of numbers, got {values!r}") from None
    if not np.all(np.isfinite(array)):
        raise ValueError(f"{owner} must contain only finite numbers, got {array.tolist()}")
    return array


@dataclass(frozen=True, eq=False)
class CameraIntrinsics:
    """Pinhole camera with optional lens distortion, as ``sensor_msgs/CameraInfo`` describes it.

    Equal (and of equal hash) when every field is, so a node can rebuild its projector only when
    the CameraInfo changes.

    Attributes
    ----------
    width, height : int
        Image size in pixels.
    K : (3, 3) float array
        Camera matrix [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] in pixels (a skew term is allowed).
    D : (0,), (5,) or (8,) float array
        Distortion coefficients in OpenCV's order: none, plumb_bob (k1 k2 p1 p2 k3) or
        rational_polynomial (k1 k2 p1 p2 k3 k4 k5 k6).
    distortion_model : str
        ``""`` (none), ``"plumb_bob"`` or ``"rational_polynomial"``.
    """

    width: int
    height: int
    K: np.ndarray | Sequence[float]
    D: np.ndarray | Sequence[float] = ()
    distortion_model: str = ""

    def __post_init__(self) -> None:
        for name in ("width", "height"):
            value = getattr(self, name)
            check_range("CameraIntrinsics", name, value, low=0, high=100_000, low_open=True, integer=True,
                        unit=" pixels")
            object.__setattr__(self, name, int(value))
        k = _finite_vector(self.K, "CameraIntrinsics.K")
        if k.size != 9:
            raise ValueError(f"CameraIntrinsics.K must have 9 numbers (a 3x3 matrix), got {k.size}")
        k = k.reshape(3, 3)
        if not (k[0, 0] > 0 and k[1, 1] > 0 and k[1, 0] == 0 and np.array_equal(k[2], [0.0, 0.0, 1.0])):
            raise ValueError("CameraIntrinsics.K must be an invertible camera matrix [[fx, s, cx], [0, fy, cy], "
                             f"[0, 0, 1]] with fx, fy > 0 (all zeros: the camera is not calibrated), got {k.tolist()}")
        if not isinstance(self.distortion_model, str) or self.distortion_model not in DISTORTION_MODELS:
            raise ValueError(f"CameraIntrinsics.distortion_model must be one of {sorted(DISTORTION_MODELS)} "
                             f"(fisheye 'equidistant' is not supported), got {self.distortion_model!r}")
        d = _finite_vector(self.D, "CameraIntrinsics.D")
        if d.size not in DISTORTION_MODELS[self.distortion_model]:
            raise ValueError(f"CameraIntrinsics.D must have {DISTORTION_MODELS[self.distortion_model][0]} "
                             f"coefficients for distortion_model {self.distortion_model!r}, got {d.size}")
        k.setflags(write=False)
        d.setflags(write=False)
        object.__setattr__(self, "K", k)
        object.__setattr__(self, "D", d)

    @classmethod
    def from_camera_info(cls, k: Sequence[float], d: Sequence[float], distortion_model: str, width: int,
                         height: int) -> "CameraIntrinsics":
        """Build from the fields of a ``sensor_msgs/CameraInfo`` (``msg.k, msg.d, msg.distortion_model, ...``).

        Parameters
        ----------
        k : 9 floats
            Row-major camera matrix.
        d : floats
            Distortion coefficients (5 for plumb_bob, 8 for rational_polynomial, none for "").
        distortion_model : str
        width, height : int
            Image size in pixels.

        Raises
        ------
        ValueError
            A field is malformed; the message names it.
        """
        return cls(width=width, height=height, K=k, D=d, distortion_model=distortion_model)

    def _key(self) -> tuple:
        return self.width, self.height, self.distortion_model, self.K.tobytes(), self.D.tobytes()

    def __eq__(self, other: object) -> bool:
        return self._key() == other._key() if isinstance(other, CameraIntrinsics) else NotImplemented

    def __hash__(self) -> int:
        return hash(self._key())

    @property
    def has_distortion(self) -> bool:
        """True when some distortion coefficient is non-zero."""
        return bool(np.any(self.D != 0))


def rotation_from_rpy_deg(roll_deg: float, pitch_deg: float, yaw_deg: float) -> np.ndarray:
    """Return the (3, 3) rotation Rz(yaw) Ry(pitch) Rx(roll), tf2's roll-pitch-yaw convention."""
    r, p, y = (math.radians(v) for v in (roll_deg, pitch_deg, yaw_deg))
    cr, sr, cp, sp, cy, sy = math.cos(r), math.sin(r), math.cos(p), math.sin(p), math.cos(y), math.sin(y)
    rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return rz @ ry @ rx


@dataclass(frozen=True)
class MountingConfig:
    """Where the camera sits on the robot: the ground-plane stage's parameters.

    The ground is the plane z = 0 of ``frame_id`` (REP-103: x forward, y left, z up); pick a frame
    whose origin is on the floor (``base_footprint`` on most robots; ``base_link`` when it is
    there). The camera's pose is either the six numbers below or ``transform``.

    From tf, for a camera whose driver or URDF publishes it as a static transform:

    - **angles**: ``ros2 run tf2_ros tf2_echo base_link camera_link`` (the camera's body frame,
      x forward, the one ``camera_optical_frame`` hangs off with the standard rotation) prints
      ``Translation: [x, y, z]`` → ``x_m, y_m, height_m`` and ``Rotation: in RPY (degree) [r, p, y]``
      → ``roll_deg, pitch_deg, yaw_deg`` as they are (tf2's RPY is this class's convention).
    - **transform**: ``ros2 run tf2_ros tf2_echo base_link camera_optical_frame`` prints a
      ``Matrix:``, the 4x4 base_T_camera_optical (pose of the optical frame — z forward, x right,
      y down — in the base frame); its 16 numbers, row by row, are ``transform``. Do not put the
      optical frame's RPY into the angles: it includes the fixed (-90°, 0, -90°) optical rotation.

    With tracker_node's ``ground.target_frame`` set, the node takes the camera's pose from tf itself at each
    image's stamp (``GroundProjector``'s ``base_T_optical``); these numbers are then only the fallback for an
    image frame tf has no transform for.

    Attributes
    ----------
    enabled : bool
        Compute ground positions at all (the node skips the stage when false).
    frame_id : str
        The base frame the positions are in.
    height_m : float
        Height of the camera centre above the ground, in metres (0, 100].
    pitch_deg : float
        Tilt of the optical axis below the horizontal, degrees, down positive (REP-103 pitch about
        y-left), in [-90, 90].
    roll_deg : float
        Rotation about the optical axis, degrees, right side down positive, in [-180, 180].
    yaw_deg : float
        Heading of the optical axis, degrees, left of x positive, in [-180, 180].
    x_m, y_m : float
        Camera centre in the base frame, metres.
    transform : sequence of 16 floats
        Row-major 4x4 base_T_camera_optical; when given it replaces the six numbers above. Its last
        row must be (0, 0, 0, 1), its rotation orthonormal within 5e-3 (tf2_echo's 3 decimals; it is
        cleaned to the nearest rotation) and its camera above the ground (z > 0). Empty or all zeros
        (the default, so that the ROS parameter is typed as a double array): use the angles.
        Stored as a tuple of floats.
    max_range_m : float
        Ground points farther than this from the point below the camera are invalid: near the
        horizon one pixel spans metres.
    """

    enabled: bool = False
    frame_id: str = "base_link"
    height_m: float = 1.0
    pitch_deg: float = 0.0
    roll_deg: float = 0.0
    yaw_deg: float = 0.0
    x_m: float = 0.0
    y_m: float = 0.0
    # Sequence, not tuple: config_io coerces tuple fields as lists of strings; this one is checked here.
    transform: Sequence[float] = (0.0,) * 16
    max_range_m: float = 50.0

    def __post_init__(self) -> None:
        if not isinstance(self.enabled, (bool, np.bool_)):
            raise ValueError(f"MountingConfig.enabled must be true or false, got {self.enabled!r}")
        if not isinstance(self.frame_id, str) or not self.frame_id or any(c.isspace() for c in self.frame_id):
            raise ValueError(f"MountingConfig.frame_id must be a non-empty frame name without spaces, "
                             f"got {self.frame_id!r}")
        bounds = {"height_m": (0.0, 100.0, False), "pitch_deg": (-90.0, 90.0, True), "roll_deg": (-180.0, 180.0, True),
                  "yaw_deg": (-180.0, 180.0, True), "x_m": (-1000.0, 1000.0, True), "y_m": (-1000.0, 1000.0, True),
                  "max_range_m": (0.0, 10_000.0, False)}
        for name, (low, high, closed) in bounds.items():
            check_range("MountingConfig", name, getattr(self, name), low=low, high=high, low_open=not closed)
        values = _finite_vector(self.transform, "MountingConfig.transform")
        if values.size not in (0, 16):
            raise ValueError(f"MountingConfig.transform must have 16 numbers (a row-major 4x4) or none, "
                             f"got {values.size}")
        object.__setattr__(self, "transform", tuple(float(v) for v in values))
        if self.uses_transform:
            self._transform_matrix()

    @property
    def uses_transform(self) -> bool:
        """True when ``transform`` is given (neither empty nor all zeros) and replaces the angles."""
        return any(v != 0 for v in self.transform)

    def _transform_matrix(self) -> np.ndarray:
        """Return ``transform`` checked, as a (4, 4) array with its rotation cleaned; ValueError naming it."""
        matrix = np.array(self.transform).reshape(4, 4)
        if not np.allclose(matrix[3], [0.0, 0.0, 0.0, 1.0], atol=1e-6):
            raise ValueError(f"MountingConfig.transform's last row must be 0 0 0 1, got {matrix[3].tolist()}")
        rotation = matrix[:3, :3]
        error = np.abs(rotation @ rotation.T - np.eye(3)).max()
        if error > _ROTATION_TOLERANCE or np.linalg.det(rotation) <= 0:
            raise ValueError("MountingConfig.transform's upper-left 3x3 must be a rotation (orthonormal, "
                             f"determinant +1; off by {error:.3g}), got {rotation.tolist()}")
        if not matrix[2, 3] > 0:
            raise ValueError(f"MountingConfig.transform puts the camera at z = {matrix[2, 3]:g} m, not above the "
                             f"ground plane z = 0 of {self.frame_id!r}")
        # Nearest rotation (polar decomposition), so printed decimals do not skew the rays.
        u, _, vt = np.linalg.svd(rotation)
        matrix[:3, :3] = u @ vt
        return matrix

    def base_T_optical(self) -> np.ndarray:
        """Return the (4, 4) pose of the camera optical frame in the base frame."""
        if self.uses_transform:
            return self._transform_matrix()
        matrix = np.eye(4)
        matrix[:3, :3] = rotation_from_rpy_deg(self.roll_deg, self.pitch_deg, self.yaw_deg) @ _OPTICAL_IN_BODY
        matrix[:3, 3] = (self.x_m, self.y_m, self.height_m)
        return matrix


@dataclass(frozen=True)
class GroundEstimates:
    """Ground-plane estimates of K foot points; rows that are not ``valid`` are NaN.

    Attributes
    ----------
    positions_xy : (K, 2) float array
        Metres, in the base frame ``frame_id``.
    position_covariance : (K, 2, 2) float array
        Square metres.
    velocities_xy : (K, 2) float array
        Metres per second (NaN everywhere when no image velocity was given).
    velocity_covariance : (K, 2, 2) float array
        (m/s)²; NaN when not given.
    valid : (K,) bool array
        The ray hit the ground in front of the camera, below the horizon and within ``max_range_m``.
    frame_id : str
    positions_z : (K,) float array, optional
        Height of each point in ``frame_id``; None: 0, the points are on its ground plane (the base frame's).
        Set when the estimates were carried into another frame (``ground_motion.GroundMotion``).
    covariance_xyz : (K, 3, 3) float array, optional
        Covariance of (x, y, z) in ``frame_id``; None: ``position_covariance`` with a zero z row and column.
    """

    positions_xy: np.ndarray
    position_covariance: np.ndarray
    velocities_xy: np.ndarray
    velocity_covariance: np.ndarray
    valid: np.ndarray
    frame_id: str
    positions_z: np.ndarray | None = None
    covariance_xyz: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.valid)

    @property
    def positions_xyz(self) -> np.ndarray:
        """(K, 3) points in ``frame_id``, metres (NaN where not ``valid``)."""
        z = np.where(self.valid, 0.0, np.nan) if self.positions_z is None else self.positions_z
        return np.column_stack([self.positions_xy, z])

    @property
    def position_covariance_xyz(self) -> np.ndarray:
        """(K, 3, 3) covariance of :attr:`positions_xyz`, m² (the flat floor: no z variance of its own)."""
        if self.covariance_xyz is not None:
            return self.covariance_xyz
        covariance = np.zeros((len(self), 3, 3))
        covariance[:, :2, :2] = self.position_covariance
        return covariance


def _rows(values: object, count: int | None, shape: tuple[int, ...], owner: str) -> np.ndarray:
    """Return ``values`` as a (K, *shape) float array; ValueError naming ``owner`` otherwise."""
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{owner} must be an array of numbers, got {type(values).__name__}") from None
    if array.ndim != 1 + len(shape) or array.shape[1:] != shape or (count is not None and len(array) != count):
        rows = "K" if count is None else str(count)
        raise ValueError(f"{owner} must have shape ({', '.join([rows, *map(str, shape)])}), got {array.shape}")
    return array


class GroundProjector:
    """Maps image foot points of one camera to the ground plane of the base frame.

    Parameters
    ----------
    intrinsics : CameraIntrinsics
    mounting : MountingConfig
        Its ``enabled`` flag is the caller's business; the projector always projects.
    base_T_optical : (4, 4) array, optional
        The camera's pose in the base frame when known otherwise (from tf at the image's stamp); it replaces the
        mounting's angles or transform, whose ``frame_id`` and ``max_range_m`` still apply. None: the mounting's.
    """

    def __init__(self, intrinsics: CameraIntrinsics, mounting: MountingConfig,
                 base_T_optical: np.ndarray | None = None) -> None:
        self.intrinsics = intrinsics
        self.mounting = mounting
        pose = mounting.base_T_optical() if base_T_optical is None else np.asarray(base_T_optical, dtype=np.float64)
        self._rotation = pose[:3, :3]  # base_R_optical: columns are the optical axes in the base frame
        self._centre = pose[:3, 3]
        self._k_inverse = np.linalg.inv(intrinsics.K)

    def to_pixels(self, points_xyz: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Project points of the base frame into the (distorted) image.

        Parameters
        ----------
        points_xyz : (N, 3) array
            Metres, base frame.

        Returns
        -------
        pixels_uv : (N, 2) array
            NaN for points not in front of the camera.
        jacobian : (N, 2, 3) array
            d(pixel) / d(point), px per metre.
        in_front : (N,) bool array
        """
        points = _rows(points_xyz, None, (3,), "GroundProjector.to_pixels: points_xyz")
        camera = (points - self._centre) @ self._rotation  # row-vector form of R^T (p - c)
        in_front = camera[:, 2] > 1e-9
        pixels = np.full((len(points), 2), np.nan)
        jacobian = np.full((len(points), 2, 3), np.nan)
        if in_front.any():
            intr = self.intrinsics
            # rvec = tvec = 0, so d(pixel)/d(tvec) is d(pixel)/d(camera point); columns 3:6 of OpenCV's Jacobian.
            uv, jac = cv2.projectPoints(camera[in_front].reshape(-1, 1, 3), np.zeros(3), np.zeros(3), intr.K,
                                        intr.D if intr.D.size else None)
            pixels[in_front] = uv.reshape(-1, 2)
            jacobian[in_front] = jac[:, 3:6].reshape(-1, 2, 3) @ self._rotation.T
        return pixels, jacobian, in_front

    def _normalised(self, pixels: np.ndarray) -> np.ndarray:
        """Undistorted normalised image coordinates (x/z, y/z) of (N, 2) pixels."""
        intr = self.intrinsics
        if not intr.has_distortion:
            return pixels @ self._k_inverse[:2, :2].T + self._k_inverse[:2, 2]
        return cv2.undistortPointsIter(pixels.reshape(-1, 1, 2), intr.K, intr.D, None, None,
                                       _UNDISTORT_CRITERIA).reshape(-1, 2)

    def project(self, foot_uv: np.ndarray, foot_covariance: np.ndarray | None = None,
                foot_velocity_uv: np.ndarray | None = None,
                velocity_covariance: np.ndarray | None = None) -> GroundEstimates:
        """Intersect the rays through K foot points with the ground and propagate their uncertainty.

        Parameters
        ----------
        foot_uv : (K, 2) array
            Foot points (bottom centre of the box) in pixels of the raw, distorted image.
        foot_covariance : (K, 2, 2) array, optional
            Their covariance, px². Omitted: ``position_covariance`` is NaN.
        foot_velocity_uv : (K, 2) array, optional
            Image velocity of the foot points, px/s. Omitted: the velocity outputs are NaN.
        velocity_covariance : (K, 2, 2) array, optional
            Its covariance, (px/s)². Omitted: ``velocity_covariance`` is NaN.

        Returns
        -------
        GroundEstimates
            Σ_ground = J Σ_px Jᵀ, v = J v_px and J Σ_v Jᵀ with J the (2, 2) Jacobian of the
            pixel-to-ground map at each foot point. Rows with a non-finite input, a ray at or above
            the horizon, behind the camera or beyond ``max_range_m`` are NaN and not ``valid``.

        Raises
        ------
        ValueError
            An argument has the wrong shape or is not numeric; the message names it.
        """
        uv = _rows(foot_uv, None, (2,), "GroundProjector.project: foot_uv")
        count = len(uv)
        given = [None if values is None else _rows(values, count, shape, f"GroundProjector.project: {name}")
                 for values, shape, name in ((foot_covariance, (2, 2), "foot_covariance"),
                                             (foot_velocity_uv, (2,), "foot_velocity_uv"),
                                             (velocity_covariance, (2, 2), "velocity_covariance"))]
        positions = np.full((count, 2), np.nan)
        valid = np.isfinite(uv).all(axis=1)
        rows = valid.nonzero()[0]
        jacobian = np.full((count, 2, 2), np.nan)
        if len(rows):
            rays = np.column_stack([self._normalised(uv[rows]), np.ones(len(rows))]) @ self._rotation.T
            down = rays[:, 2] < 0  # at or above the horizon a ray never meets the ground ahead
            scale = np.where(down, -self._centre[2] / np.where(down, rays[:, 2], -1.0), np.nan)
            ground = self._centre[:2] + scale[:, None] * rays[:, :2]
            reach = np.hypot(*(ground - self._centre[:2]).T)
            hit = down & (reach <= self.mounting.max_range_m)
            pixels, forward, _ = self.to_pixels(np.column_stack([ground, np.zeros(len(rows))]))
            # The forward map checks the undistortion: it converged to the point whose image is this pixel.
            hit &= np.hypot(*(pixels - uv[rows]).T) <= _REPROJECTION_TOLERANCE_PX
            forward_xy = forward[:, :, :2]  # the ground moves only in x and y
            det = np.linalg.det(np.where(hit[:, None, None], forward_xy, np.eye(2)))
            hit &= np.abs(det) > 1e-12
            jacobian[rows[hit]] = np.linalg.inv(forward_xy[hit])
            positions[rows[hit]] = ground[hit]
            valid[rows[~hit]] = False

        def spread(covariance: np.ndarray | None) -> np.ndarray:
            if covariance is None:
                return np.full((count, 2, 2), np.nan)
            return np.einsum("kij,kjl,kml->kim", jacobian, covariance, jacobian)

        velocities = (np.full((count, 2), np.nan) if given[1] is None
                      else np.einsum("kij,kj->ki", jacobian, given[1]))
        return GroundEstimates(positions, spread(given[0]), velocities, spread(given[2]), valid,
                               self.mounting.frame_id)


#: Rows of the Kalman state [cx, cy, a, h, vcx, vcy, va, vh] giving the foot point (cx, cy + h/2)
#: and its velocity (vcx, vcy + vh/2).
_FOOT_OF_STATE = np.array([[1.0, 0, 0, 0, 0, 0, 0, 0], [0, 1.0, 0, 0.5, 0, 0, 0, 0]])
_FOOT_VELOCITY_OF_STATE = np.array([[0, 0, 0, 0, 1.0, 0, 0, 0], [0, 0, 0, 0, 0, 1.0, 0, 0.5]])


def foot_point_from_kalman(mean_xyah: np.ndarray,
                           covariance: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Foot point and its image velocity from the tracker's Kalman states.

    The state is [cx, cy, aspect, height, vcx, vcy, vaspect, vheight] in pixels and pixels per
    frame; the foot point (cx, cy + h/2) and its velocity (vcx, vcy + vh/2) are linear in it, so
    their covariances are A Σ Aᵀ exactly. The position-velocity cross-covariance is dropped.

    Parameters
    ----------
    mean_xyah : (K, 8) array
    covariance : (K, 8, 8) array

    Returns
    -------
    foot_uv : (K, 2) array, px
    foot_covariance : (K, 2, 2) array, px²
    velocity_uv_per_frame : (K, 2) array, px per frame
        Multiply by the frame rate for px/s, the unit :meth:`GroundProjector.project` takes
        (and its covariance by the frame rate squared).
    velocity_covariance_per_frame : (K, 2, 2) array, (px per frame)²

    Raises
    ------
    ValueError
        An argument has the wrong shape; the message names it.
    """
    mean = _rows(mean_xyah, None, (8,), "foot_point_from_kalman: mean_xyah")
    cov = _rows(covariance, len(mean), (8, 8), "foot_point_from_kalman: covariance")
    a, b = _FOOT_OF_STATE, _FOOT_VELOCITY_OF_STATE
    return mean @ a.T, a @ cov @ a.T, mean @ b.T, b @ cov @ b.T

"""The embodied agent of ZSON "config A" (used unchanged by A²Nav) and camera intrinsics.

Every number here is a field with a documented default; nothing downstream
repeats them as literals.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .errors import InputError

#: Discrete actions, habitat ids.
STOP, MOVE_FORWARD, TURN_LEFT, TURN_RIGHT = 0, 1, 2, 3
ACTION_NAMES = ("STOP", "MOVE_FORWARD", "TURN_LEFT", "TURN_RIGHT")
MAX_EPISODE_STEPS = 100_000
"""Largest episode step limit (ZSON: 500)."""
MAX_IMAGE_SIDE = 4096
"""Largest rendered image side (px) a config may ask for (ZSON renders 128)."""


@dataclass(frozen=True)
class AgentConfig:
    """Agent body, camera and motion (ZSON config A)."""

    radius: float = 0.1
    """Agent cylinder radius (m): navigable cells keep this clearance from obstacles."""
    height: float = 1.5
    """Agent height (m): vertical clearance a navigable cell needs."""
    max_climb: float = 0.2
    """Largest step up or down (m) the agent walks over."""
    camera_height: float = 1.25
    """Camera height above the floor (m)."""
    image_width: int = 128
    """Rendered image width (px)."""
    image_height: int = 128
    """Rendered image height (px)."""
    hfov_deg: float = 90.0
    """Horizontal field of view of the RGB camera (degrees)."""
    forward_step: float = 0.25
    """Distance of MOVE_FORWARD (m)."""
    turn_deg: float = 30.0
    """Angle of TURN_LEFT / TURN_RIGHT (degrees)."""
    collision_substep: float = 0.05
    """Sub-step length (m) at which a forward move is checked against the navigable map."""
    max_steps: int = 500
    """Episode step limit."""
    success_distance: float = 1.0
    """STOP within this geodesic distance (m) of the goal is a success."""
    angle_success_deg: float = 25.0
    """Angle success: success and heading within this angle of the goal rotation."""

    def __post_init__(self) -> None:
        for name in ("radius", "height", "forward_step", "turn_deg", "collision_substep", "success_distance"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise InputError(f"AgentConfig.{name} must be a finite number > 0, got {getattr(self, name)}")
        for name in ("image_width", "image_height"):
            if not 1 <= getattr(self, name) <= MAX_IMAGE_SIDE:
                raise InputError(f"AgentConfig.{name} must be in 1..{MAX_IMAGE_SIDE} px, got {getattr(self, name)}")
        if not 0 < self.angle_success_deg <= 180:
            raise InputError(f"AgentConfig.angle_success_deg must be in (0, 180], got {self.angle_success_deg}")
        if not 1 <= self.max_steps <= MAX_EPISODE_STEPS:
            raise InputError(f"AgentConfig.max_steps must be in 1..{MAX_EPISODE_STEPS:,}, got {self.max_steps}")
        for name in ("max_climb", "camera_height"):
            if not (math.isfinite(getattr(self, name)) and getattr(self, name) >= 0):
                raise InputError(f"AgentConfig.{name} must be a finite number >= 0, got {getattr(self, name)}")
        if not 0 < self.hfov_deg < 180:
            raise InputError(f"AgentConfig.hfov_deg must be in (0, 180), got {self.hfov_deg}")

    @property
    def focal_length_px(self) -> float:
        """Pinhole focal length in pixels from the horizontal FOV."""
        return 0.5 * self.image_width / math.tan(math.radians(self.hfov_deg) / 2)

    def intrinsics(self) -> np.ndarray:
        """(3, 3) camera matrix, principal point at the image centre."""
        f = self.focal_length_px
        return np.array([[f, 0, self.image_width / 2], [0, f, self.image_height / 2], [0, 0, 1]], dtype=np.float64)

    def to_dict(self) -> dict:
        return asdict(self)


def libm(function, *arrays) -> np.ndarray:
    """``function`` (one of :mod:`math`'s, i.e. the C library's) applied elementwise over
    the broadcast float64 ``arrays``.

    numpy's own ``sin``, ``cos`` and ``arctan2`` run SIMD kernels chosen for the CPU at run
    time (AVX-512 machines take other kernels than AVX2 ones), whose last bits differ; the
    poses written into shards are computed here instead, so that they are the same on
    every x86-64 machine with the same C library.

    >>> libm(math.atan2, [1.0, 0.0], -1.0).tolist() == [math.atan2(1.0, -1.0), math.pi]
    True
    >>> libm(math.sin, np.zeros((0, 2))).shape
    (0, 2)
    >>> f"{libm(math.atan2, 1.0, 1.0):.4f}"  # a scalar, as np.arctan2(1.0, 1.0) is
    '0.7854'
    """
    values = np.broadcast_arrays(*(np.asarray(a, dtype=np.float64) for a in arrays))
    flat = [v.ravel().tolist() for v in values]
    out = np.fromiter(map(function, *flat), np.float64, count=values[0].size).reshape(values[0].shape)
    return out[()] if out.ndim == 0 else out  # a scalar for scalars, as numpy's own functions give


def yaw_to_quaternion(yaw: float | np.ndarray) -> np.ndarray:
    """Yaw about +Y (rad) → quaternion ``[x, y, z, w]`` = ``[0, sin θ/2, 0, cos θ/2]``.

    >>> yaw_to_quaternion(0.0).tolist()
    [0.0, 0.0, 0.0, 1.0]
    """
    half = np.asarray(yaw, dtype=np.float64) / 2
    q = np.zeros(half.shape + (4,))
    q[..., 1] = libm(math.sin, half)
    q[..., 3] = libm(math.cos, half)
    return q


def quaternion_to_yaw(q: np.ndarray) -> np.ndarray:
    """Inverse of :func:`yaw_to_quaternion` for yaw-only quaternions ``[x, y, z, w]``."""
    q = np.asarray(q, dtype=np.float64)
    return 2.0 * libm(math.atan2, q[..., 1], q[..., 3])


def heading_vector(yaw: float | np.ndarray) -> np.ndarray:
    """Unit x-z direction the agent faces at ``yaw``: yaw 0 looks along −Z.

    A rotation by θ about +Y maps (0, 0, −1) to (−sin θ, 0, −cos θ).
    """
    return np.stack([-libm(math.sin, yaw), -libm(math.cos, yaw)], axis=-1)


def yaw_from_direction(dx: float | np.ndarray, dz: float | np.ndarray) -> np.ndarray:
    """Yaw (rad) whose heading is the x-z direction (dx, dz)."""
    return libm(math.atan2, -np.asarray(dx, dtype=np.float64), -np.asarray(dz, dtype=np.float64))


def wrap_angle(angle: float | np.ndarray) -> np.ndarray:
    """Wrap to (−π, π]."""
    a = np.asarray(angle, dtype=np.float64)
    return np.pi - np.mod(np.pi - a, 2 * np.pi)


def world_from_camera(position: np.ndarray, yaw: float, camera_height: float) -> np.ndarray:
    """(4, 4) pose of the camera (OpenGL convention: looks along −Z, +Y up) for an agent
    standing at ``position`` (its feet, world frame) with heading ``yaw``."""
    c, s = math.cos(yaw), math.sin(yaw)
    pose = np.eye(4)
    pose[:3, :3] = [[c, 0, s], [0, 1, 0], [-s, 0, c]]
    pose[:3, 3] = [position[0], position[1] + camera_height, position[2]]
    return pose

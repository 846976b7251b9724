"""The probe navigator's observation: what the agent would know without perception.

An egocentric, heading-up crop of the known navigable map, a second plane marking the
goal image camera's position when it falls inside the crop, and that camera's pose in
the agent's frame (distance, bearing, relative yaw). Pure numpy, no torch: the
environments compute it (:mod:`a2train.env`), the probe policy unpacks it
(:mod:`a2train.probe`).

Layout of one observation, a flat ``(PROBE_BYTES,)`` uint8 vector so that it travels
through the same buffers as images do (32 cells: 276 bytes a frame)::

    [0 : size²/8)            navigable plane, bits (np.packbits, row-major, row 0 = ahead)
    [size²/8 : size²/4)      goal plane, bits: cells within goal_marker_m of the goal camera
    [size²/4 : + 4·POSE)     POSE float32 (little-endian): distance / distance_scale_m,
                             sin and cos of the bearing, sin and cos of the relative yaw

Crop frame: the agent sits at the centre, facing row 0 (up); column index grows to
its right. Cell ``(r, c)`` covers ``forward = (size/2 − r − ½)·cell_m``,
``right = (c + ½ − size/2)·cell_m``; bearing is the angle from the heading to the goal,
positive to the left (counter-clockwise seen from above, as yaw).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from a2data.agent import wrap_angle
from a2data.errors import InputError
from a2data.navmap import NavMap

#: Goal-pose features per observation (distance, sin/cos bearing, sin/cos relative yaw).
POSE_FEATURES = 5
#: Bytes of the pose features (float32).
POSE_BYTES = 4 * POSE_FEATURES


@dataclass(frozen=True)
class ProbeViewConfig:
    """Crop and goal encoding of the probe observation."""

    size: int = 32
    """Side of the crop in cells (a multiple of 8)."""
    cell_m: float = 0.2
    """Side of one crop cell (m): 32 cells at 0.2 m see 3.2 m each way, as 64 at 0.1 m would
    for a quarter of the convolution cost (a doorway is still 3–5 cells wide)."""
    goal_marker_m: float = 0.3
    """Radius (m) of the disc that marks the goal camera's position in the goal plane."""
    distance_scale_m: float = 4.0
    """Metres per unit of the distance feature."""

    def __post_init__(self) -> None:
        if self.size < 8 or self.size % 8:
            raise InputError(f"probe view size must be a positive multiple of 8, got {self.size}")
        if not (self.cell_m > 0 and self.goal_marker_m >= 0 and self.distance_scale_m > 0):
            raise InputError(f"probe view cell_m and distance_scale_m must be > 0, goal_marker_m >= 0; got "
                             f"{self.cell_m}, {self.distance_scale_m}, {self.goal_marker_m}")

    @property
    def plane_bytes(self) -> int:
        return self.size * self.size // 8

    @property
    def num_bytes(self) -> int:
        """Length of one packed observation."""
        return 2 * self.plane_bytes + POSE_BYTES


def goal_pose_features(position_xz: np.ndarray, yaw: float, goal_xz: np.ndarray, goal_yaw: float,
                       distance_scale_m: float) -> np.ndarray:
    """(POSE_FEATURES,) float32: distance / scale, sin/cos of the bearing, sin/cos of the relative yaw.

    >>> goal_pose_features(np.zeros(2), 0.0, np.array([0.0, -2.0]), np.pi / 2, 4.0).round(3).tolist()
    [0.5, 0.0, 1.0, 1.0, 0.0]
    """
    d = np.asarray(goal_xz, np.float64) - np.asarray(position_xz, np.float64)
    distance = float(np.hypot(d[0], d[1]))
    # yaw of the direction to the goal: heading (-sin, -cos) ⇒ atan2(-dx, -dz)
    bearing = float(wrap_angle(np.arctan2(-d[0], -d[1]) - yaw)) if distance > 1e-9 else 0.0
    relative = float(wrap_angle(goal_yaw - yaw))
    return np.array([distance / distance_scale_m, np.sin(bearing), np.cos(bearing), np.sin(relative),
                     np.cos(relative)], np.float32)


def crop_sources(navmap: NavMap, position_xz: np.ndarray, yaw: float, config: ProbeViewConfig) -> np.ndarray:
    """(2, 3) affine map from crop pixel (col, row) to source map (col, row), for
    ``cv2.warpAffine(..., WARP_INVERSE_MAP)``."""
    s, c = np.sin(yaw), np.cos(yaw)
    heading, right = np.array([-s, -c]), np.array([c, -s])
    half, cell = config.size / 2, config.cell_m
    # world(col, row) = p + forward·heading + right·right, forward = (half − row − ½)·cell, right = (col + ½ − half)·cell
    origin = np.asarray(position_xz, np.float64) + (half - 0.5) * cell * heading + (0.5 - half) * cell * right
    d_col, d_row = cell * right, -cell * heading  # world step per crop column / row
    res = navmap.resolution
    # source col = (x − x0)/res − ½, row = (z − z0)/res − ½
    return np.array([[d_col[0] / res, d_row[0] / res, (origin[0] - navmap.x0) / res - 0.5],
                     [d_col[1] / res, d_row[1] / res, (origin[1] - navmap.z0) / res - 0.5]])


def egocentric_crop(navmap: NavMap, position_xz: np.ndarray, yaw: float, config: ProbeViewConfig) -> np.ndarray:
    """(size, size) bool: the navigable map around the agent, heading up; off the map is not navigable."""
    import cv2

    matrix = crop_sources(navmap, position_xz, yaw, config)
    out = cv2.warpAffine(navmap.navigable.astype(np.uint8), matrix, (config.size, config.size),
                         flags=cv2.INTER_NEAREST | cv2.WARP_INVERSE_MAP, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    return out.astype(bool)


def goal_plane(position_xz: np.ndarray, yaw: float, goal_xz: np.ndarray, config: ProbeViewConfig) -> np.ndarray:
    """(size, size) bool: crop cells whose centre is within ``goal_marker_m`` of the goal (empty when it is outside)."""
    d = np.asarray(goal_xz, np.float64) - np.asarray(position_xz, np.float64)
    s, c = np.sin(yaw), np.cos(yaw)
    forward, right = -s * d[0] - c * d[1], c * d[0] - s * d[1]
    half, cell = config.size / 2, config.cell_m
    centres = (np.arange(config.size) + 0.5 - half) * cell
    rows_forward, cols_right = -centres, centres  # row r covers forward = −centres[r]
    return ((rows_forward[:, None] - forward) ** 2 + (cols_right[None, :] - right) ** 2) <= config.goal_marker_m ** 2


def probe_observation(navmap: NavMap, position_xz: np.ndarray, yaw: float, goal_xz: np.ndarray, goal_yaw: float,
                      config: ProbeViewConfig) -> np.ndarray:
    """(config.num_bytes,) uint8: one packed observation (layout in the module docstring)."""
    planes = np.concatenate([np.packbits(egocentric_crop(navmap, position_xz, yaw, config)),
                             np.packbits(goal_plane(position_xz, yaw, goal_xz, config))])
    pose = goal_pose_features(position_xz, yaw, goal_xz, goal_yaw, config.distance_scale_m).astype("<f4")
    return np.concatenate([planes, pose.view(np.uint8)])


def probe_observations(navmap: NavMap, positions_xz: np.ndarray, yaws: np.ndarray, goal_xz: np.ndarray,
                       goal_yaw: float, config: ProbeViewConfig) -> np.ndarray:
    """(m, 2) positions and (m,) yaws → (m, config.num_bytes) uint8, one row per pose."""
    rows = [probe_observation(navmap, p, float(y), goal_xz, goal_yaw, config) for p, y in zip(positions_xz, yaws)]
    return np.stack(rows) if rows else np.zeros((0, config.num_bytes), np.uint8)


def unpack_observation(observation: np.ndarray, config: ProbeViewConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Inverse of :func:`probe_observation` (numpy; tests and figures) → (map, goal plane, pose features)."""
    observation = np.asarray(observation, np.uint8)
    n = config.plane_bytes
    shape = (config.size, config.size)
    return (np.unpackbits(observation[:n]).reshape(shape).astype(bool),
            np.unpackbits(observation[n:2 * n]).reshape(shape).astype(bool),
            observation[2 * n:2 * n + POSE_BYTES].copy().view("<f4").astype(np.float32))

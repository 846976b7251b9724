"""One episode as stored (:class:`EpisodeRecord`) and the checks of its fields.

A record is the unit every layer passes around: sampling makes them, shards
(:mod:`a2data.shards`) turn them into Parquet rows and back, the reader and the
exporters read them. This module needs only numpy, so sampling (and anything
else that makes or reads records in memory) does not import pyarrow; the record's
fields are checked against the Parquet schema where both meet, in
:mod:`a2data.shards`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, fields
from typing import Any, Callable

import numpy as np

from a2data.agent import ACTION_NAMES

PATH_COMPONENT = re.compile(r"[A-Za-z0-9_-][A-Za-z0-9._-]*")
"""What an action name or scene id must look like to be a folder name."""
PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
JPEG_SIGNATURE = b"\xff\xd8\xff"
ROTATION_NORM_TOLERANCE = 1e-5
"""Largest accepted | |q| - 1 | of a stored quaternion."""
INT64_MAX = np.iinfo(np.int64).max
INT32_MAX = np.iinfo(np.int32).max


def _is_int(value: Any) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, (bool, np.bool_))


def _is_real(value: Any) -> bool:
    return (_is_int(value) or isinstance(value, (float, np.floating))) and np.isfinite(value)


@dataclass(frozen=True, eq=False, repr=False)
class EpisodeRecord:
    """One episode as stored: a row of :data:`a2data.shards.EPISODE_SCHEMA` (same names, same order).

    Arrays are copied to read-only numpy arrays; scalars to Python ints/floats.
    Every bad field is reported in one ``ValueError``.
    """

    episode_id: int
    """Dense index of the episode within its (scene, action), from 0."""
    scene_id: str
    action: str
    """Action name (``goTo``, ``goPast``, ``goInto``, ``goThrough``, ``exit``)."""
    level: int
    """Floor level of the episode."""
    region_id: int
    """Region the action refers to, -1 if none (goTo, goPast)."""
    region_label: str
    """Label of ``region_id``, "" if none."""
    entrance_ids: np.ndarray
    """(k,) int32 entrances of the region the episode uses (goInto/exit: 1, goThrough: 2)."""
    start_position: np.ndarray
    """(3,) float64."""
    start_rotation: np.ndarray
    """(4,) float64 quaternion [x, y, z, w]."""
    goal_position: np.ndarray
    """(3,) float64: where success distance is measured."""
    goal_rotation: np.ndarray
    """(4,) float64: heading for angle success."""
    goal_radius: float
    """Success distance (m)."""
    goal_image_position: np.ndarray
    """(3,) float64 agent position (floor) the goal image is taken from."""
    goal_image_rotation: np.ndarray
    """(4,) float64 agent rotation of the goal image."""
    goal_image: bytes
    """Encoded goal image (PNG)."""
    geodesic_distance: float
    euclidean_distance: float
    path: np.ndarray
    """(n, 3) float64 path points from start to end, n >= 1."""
    expert_actions: np.ndarray
    """(m,) int8 action ids (``a2data.agent``) that the expert follower takes."""
    seed: int
    """Seed of the shard the episode was sampled in."""

    def __post_init__(self) -> None:
        problems: list[str] = []
        for name, check in _RECORD_CHECKS.items():
            try:
                object.__setattr__(self, name, check(getattr(self, name)))
            except (ValueError, TypeError) as e:
                problems.append(f"{name}: {e}")
        if problems:
            where = f"scene {self.scene_id!r}, action {self.action!r}, episode {self.episode_id!r}"
            raise ValueError(f"invalid EpisodeRecord ({where}): " + "; ".join(problems))

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, EpisodeRecord):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if a.shape != b.shape or not np.array_equal(a, b):
                    return False
            elif a != b:
                return False
        return True

    __hash__ = None  # type: ignore[assignment]

    def __repr__(self) -> str:
        return (
            f"EpisodeRecord(scene_id={self.scene_id!r}, action={self.action!r}, episode_id={self.episode_id}, "
            f"geodesic_distance={self.geodesic_distance:.3f}, path={len(self.path)} points, "
            f"expert_actions={len(self.expert_actions)}, goal_image={len(self.goal_image)} bytes)"
        )


def _int_check(lo: int, hi: int) -> Callable[[Any], int]:
    def check(value: Any) -> int:
        if not _is_int(value) or not lo <= value <= hi:
            raise ValueError(f"expected an int in [{lo}, {hi}], got {value!r}")
        return int(value)

    return check


def _real_check(lo: float, lo_inclusive: bool) -> Callable[[Any], float]:
    def check(value: Any) -> float:
        if not _is_real(value) or value < lo or (value == lo and not lo_inclusive):
            raise ValueError(f"expected a finite float {'>=' if lo_inclusive else '>'} {lo}, got {value!r}")
        return float(value)

    return check


def _name_check(value: Any) -> str:
    if not isinstance(value, str) or not PATH_COMPONENT.fullmatch(value):
        raise ValueError(f"expected a non-empty name of letters, digits, '-', '_', '.', got {value!r}")
    return value


def _str_check(value: Any) -> str:
    if not isinstance(value, str):
        raise ValueError(f"expected a str, got {type(value).__name__}")
    return value


def _frozen(array: np.ndarray) -> np.ndarray:
    array = np.ascontiguousarray(array)
    array.setflags(write=False)
    return array


def _vector_check(size: int, unit: bool = False) -> Callable[[Any], np.ndarray]:
    def check(value: Any) -> np.ndarray:
        v = np.array(value, dtype=np.float64)
        if v.shape != (size,) or not np.all(np.isfinite(v)):
            raise ValueError(f"expected ({size},) finite floats, got shape {v.shape}")
        if unit and abs(np.linalg.norm(v) - 1.0) > ROTATION_NORM_TOLERANCE:
            raise ValueError(f"expected a unit quaternion [x, y, z, w], got norm {np.linalg.norm(v):.6f}")
        return _frozen(v)

    return check


def _int_vector_check(lo: int, hi: int, dtype: type, what: str) -> Callable[[Any], np.ndarray]:
    def check(value: Any) -> np.ndarray:
        v = np.array(value).reshape(-1) if np.size(value) == 0 else np.array(value)
        if v.ndim != 1 or (v.size and (v.dtype.kind not in "iu" or v.min() < lo or v.max() > hi)):
            raise ValueError(f"expected (k,) {what} in [{lo}, {hi}], got {v.dtype} shape {v.shape}")
        return _frozen(v.astype(dtype))

    return check


def _path_check(value: Any) -> np.ndarray:
    v = np.array(value, dtype=np.float64)
    if v.ndim != 2 or v.shape[1] != 3 or len(v) < 1 or not np.all(np.isfinite(v)):
        raise ValueError(f"expected (n>=1, 3) finite floats, got shape {v.shape}")
    return _frozen(v)


def _image_check(value: Any) -> bytes:
    if not isinstance(value, (bytes, bytearray, memoryview)):
        raise ValueError(f"expected encoded image bytes, got {type(value).__name__}")
    value = bytes(value)
    if not (value.startswith(PNG_SIGNATURE) or value.startswith(JPEG_SIGNATURE)):
        raise ValueError(f"expected PNG (or JPEG) bytes, got {len(value)} bytes starting {value[:8]!r}")
    return value


_RECORD_CHECKS: dict[str, Callable[[Any], Any]] = {
    "episode_id": _int_check(0, INT64_MAX),
    "scene_id": _name_check,
    "action": _name_check,
    "level": _int_check(-INT32_MAX, INT32_MAX),
    "region_id": _int_check(-1, INT32_MAX),
    "region_label": _str_check,
    "entrance_ids": _int_vector_check(0, INT32_MAX, np.int32, "entrance ids"),
    "start_position": _vector_check(3),
    "start_rotation": _vector_check(4, unit=True),
    "goal_position": _vector_check(3),
    "goal_rotation": _vector_check(4, unit=True),
    "goal_radius": _real_check(0.0, lo_inclusive=False),
    "goal_image_position": _vector_check(3),
    "goal_image_rotation": _vector_check(4, unit=True),
    "goal_image": _image_check,
    "geodesic_distance": _real_check(0.0, lo_inclusive=True),
    "euclidean_distance": _real_check(0.0, lo_inclusive=True),
    "path": _path_check,
    "expert_actions": _int_vector_check(0, len(ACTION_NAMES) - 1, np.int8, "action ids"),
    "seed": _int_check(0, INT64_MAX),
}
assert tuple(_RECORD_CHECKS) == tuple(f.name for f in fields(EpisodeRecord))

"""VLN metrics as VLN-CE defines them, and CSR across evaluation sets.

For one episode with agent positions ``p_0 … p_T`` (x-z, metres), reference path
``r``, goal ``g``, shortest start–goal geodesic distance ``d*`` and success radius
``ρ`` (3 m):

- navigation error NE = geodesic distance from ``p_T`` to ``g``;
- success = the agent called STOP to end its last sub-task (not m_s cutting it, not
  the step limit m_e) with NE < ρ — VLN-CE counts success only when STOP was called,
  and, as VLN-CE, habitat and R2R, strictly inside the radius;
- oracle success = some ``p_t`` with geodesic distance < ρ to ``g``;
- SPL = success · d* / max(d*, path length), path length = Σ |p_t − p_{t−1}|;
- nDTW = exp(−DTW(p, r) / (|r| · ρ)), DTW with Euclidean point distances (3-D, as
  VLN-CE), ``p`` with repeated positions dropped and ``r`` the ground-truth
  ``locations`` (the expert's poses, one per action, as VLN-CE's ``_gt.json.gz``
  holds them), so the expert scores nDTW 1;
- SDTW = success · nDTW;
- sub-task success: the agent is within ``subtask_radius`` (≤) of the sub-task's end
  when the sub-task ends (STOP or m_s);
- CSR(a, b) = 1 − |SR_a − SR_b| / max(SR_a, SR_b) (paper §4: consistency of success
  across two evaluation sets).

>>> import numpy as np
>>> r = np.array([[0.0, 0.0], [1.0, 0.0]])
>>> round(ndtw(r, r, 3.0), 6), round(csr(0.2, 0.1), 3)
(1.0, 0.5)
>>> ndtw(r, r[:0])
Traceback (most recent call last):
...
ValueError: nDTW: the reference has no points
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

SUCCESS_DISTANCE = 3.0
"""VLN-CE's success radius (m)."""


def dtw(a: np.ndarray, b: np.ndarray) -> float:
    """Dynamic-time-warping distance of (n, d) and (m, d) point sequences (Euclidean steps)."""
    a, b = np.asarray(a, np.float64), np.asarray(b, np.float64)
    if len(a) == 0 or len(b) == 0:
        return math.inf
    cost = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=-1)
    table = np.full((len(a) + 1, len(b) + 1), np.inf)
    table[0, 0] = 0.0
    for i in range(1, len(a) + 1):
        row, prev = table[i], table[i - 1]
        for j in range(1, len(b) + 1):
            row[j] = cost[i - 1, j - 1] + min(prev[j], row[j - 1], prev[j - 1])
    return float(table[-1, -1])


def check_finite(name: str, values) -> np.ndarray:
    """``values`` as float64; ValueError naming ``name`` and the first bad entry when one is NaN or infinite."""
    values = np.asarray(values, np.float64)
    if values.ndim == 0:
        bad = [] if np.isfinite(values) else [0]
    else:
        bad = np.flatnonzero(~np.isfinite(values).reshape(len(values), -1).all(axis=1)) if values.size else []
    if len(bad):
        where = f" (entry {int(bad[0])} of {len(values)}: {values[bad[0]].tolist()})" if values.ndim else f" ({values})"
        raise ValueError(f"{name} is not finite{where}")
    return values


def ndtw(trajectory: np.ndarray, reference: np.ndarray, success_distance: float = SUCCESS_DISTANCE) -> float:
    """exp(−DTW / (|reference| · success_distance)) of (n, d) and (m, d) points; ValueError
    when either has no points or a NaN / infinite coordinate (no silent nan or 0)."""
    reference = check_finite("nDTW: a reference point", reference)
    trajectory = check_finite("nDTW: an agent point", trajectory)
    if len(reference) == 0:
        raise ValueError("nDTW: the reference has no points")
    if len(trajectory) == 0:
        raise ValueError("nDTW: the trajectory has no points")
    return float(math.exp(-dtw(trajectory, reference) / (len(reference) * success_distance)))


def dedupe(points: np.ndarray) -> np.ndarray:
    """(n, d) points with consecutive repeats dropped (turns and STOP do not move the agent)."""
    points = np.asarray(points, np.float64)
    if len(points) < 2:
        return points
    keep = np.concatenate([[True], np.any(np.abs(np.diff(points, axis=0)) > 1e-9, axis=1)])
    return points[keep]


def densify(path: np.ndarray, step: float) -> np.ndarray:
    """(n, d) polyline → points every ``step`` metres of arc length, both ends included."""
    path = np.asarray(path, np.float64)
    if len(path) < 2:
        return path
    seg = np.linalg.norm(np.diff(path, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    if arc[-1] <= 0:
        return path[:1]
    # whole steps strictly before the end: np.arange may round its last value onto the end
    # itself (arange(0, 2.1, 0.3) ends at 2.1), which would give the last point twice
    count = int(math.ceil(arc[-1] / step))
    s = step * np.arange(count)
    s = np.append(s[s < arc[-1] - 1e-9 * max(1.0, arc[-1])], arc[-1])
    return np.column_stack([np.interp(s, arc, path[:, k]) for k in range(path.shape[1])])


def path_length(points: np.ndarray) -> float:
    points = np.asarray(points, np.float64)
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum()) if len(points) > 1 else 0.0


@dataclass(frozen=True)
class EpisodeMetrics:
    """The metrics of one VLN episode (see the module docstring)."""

    success: float
    spl: float
    navigation_error: float
    oracle_success: float
    ndtw: float
    sdtw: float
    path_length: float
    steps: int
    subtask_success: tuple[float, ...]
    """Per sub-task: 1.0 / 0.0 (sub-tasks never started count as failed)."""

    def as_dict(self) -> dict:
        out = {k: getattr(self, k) for k in ("success", "spl", "navigation_error", "oracle_success", "ndtw", "sdtw",
                                             "path_length", "steps")}
        out["subtask_success"] = list(self.subtask_success)
        return out


def episode_metrics(positions: np.ndarray, distances_to_goal: np.ndarray, stopped: bool, shortest: float,
                    reference: np.ndarray, subtask_end_distances: list[float], num_subtasks: int,
                    success_distance: float = SUCCESS_DISTANCE, subtask_radius: float = 1.0) -> EpisodeMetrics:
    """Metrics of one episode; ValueError naming the input when a number is NaN or infinite.

    positions : (T + 1, d) agent positions, start first (d = 3 as VLN-CE; 2 for x-z).
    distances_to_goal : (T + 1,) geodesic distance of each position to the final goal.
    stopped : the agent called STOP to end its last sub-task (not m_s, not the step limit).
    shortest : geodesic start–goal distance d* (m).
    reference : (n, d) the ground-truth locations nDTW compares against.
    subtask_end_distances : per finished sub-task, the agent's distance to its end when it ended.
    """
    positions = check_finite("an agent position", positions)
    distances_to_goal = check_finite("a distance to the goal", distances_to_goal)
    check_finite("the shortest start-goal distance", shortest)
    check_finite("a sub-task end distance", np.asarray(subtask_end_distances, np.float64).reshape(-1))
    if len(distances_to_goal) != len(positions):
        raise ValueError(f"{len(distances_to_goal)} distances to the goal for {len(positions)} positions")
    ne = float(distances_to_goal[-1])
    success = float(bool(stopped) and ne < success_distance)
    length = path_length(positions)
    spl = success * shortest / max(shortest, length) if max(shortest, length) > 0 else success
    n = ndtw(dedupe(positions), reference, success_distance)
    subtask = [float(d <= subtask_radius) for d in subtask_end_distances[:num_subtasks]]
    subtask += [0.0] * (num_subtasks - len(subtask))
    return EpisodeMetrics(success, float(spl), ne, float(np.min(distances_to_goal) < success_distance), n,
                          success * n, length, len(positions) - 1, tuple(subtask))


def csr(success_a: float, success_b: float) -> float:
    """Cross-set success-rate consistency 1 − |SR_a − SR_b| / max(SR_a, SR_b) (nan when both are 0)."""
    top = max(success_a, success_b)
    return float(1.0 - abs(success_a - success_b) / top) if top > 0 else math.nan


def mean_interval(values, z: float = 1.96) -> tuple[float, float]:
    """Mean and half-width of its normal 95 % interval (z · std / √n)."""
    values = np.asarray(values, np.float64)
    if len(values) == 0:
        return math.nan, math.nan
    half = z * values.std(ddof=1) / math.sqrt(len(values)) if len(values) > 1 else math.nan
    return float(values.mean()), float(half)

"""VLN metrics as VLN-CE defines them, and CSR across evaluation sets.

For one episode with agent positions ``p_0 … p_T`` (x-z, metres), reference path
``r``, goal ``g``, shortest start–goal geodesic distance ``d*`` and success radius
``ρ`` (3 m):

- navigation error NE = geodesic distance from ``p_T`` to ``g``;
- success = the agent ended the episode itself (STOP of its last sub-task, not the
  step limit m_e) with NE ≤ ρ — VLN-CE counts success only when STOP was called;
- oracle success = some ``p_t`` within ρ of ``g`` (geodesic);
- SPL = success · d* / max(d*, path length), path length = Σ |p_t − p_{t−1}|;
- nDTW = exp(−DTW(p, r) / (|r| · ρ)), DTW with Euclidean point distances, ``p`` with
  repeated positions dropped and ``r`` the reference path sampled every forward step
  (VLN-CE uses the expert's dense poses), so nDTW(r, r) = 1;
- SDTW = success · nDTW;
- sub-task success: the agent is within ``subtask_radius`` of the sub-task's end when
  the sub-task ends (STOP or m_s);
- CSR(a, b) = 1 − |SR_a − SR_b| / max(SR_a, SR_b) (paper §4: consistency of success
  across two evaluation sets).

>>> import numpy as np
>>> r = np.array([[0.0, 0.0], [1.0, 0.0]])
>>> round(ndtw(r, r, 3.0), 6), round(csr(0.2, 0.1), 3)
(1.0, 0.5)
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


def ndtw(trajectory: np.ndarray, reference: np.ndarray, success_distance: float = SUCCESS_DISTANCE) -> float:
    """exp(−DTW / (|reference| · success_distance))."""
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
    s = np.append(np.arange(0.0, arc[-1], step), arc[-1])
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


def episode_metrics(positions_xz: np.ndarray, distances_to_goal: np.ndarray, stopped: bool, shortest: float,
                    reference_xz: np.ndarray, subtask_end_distances: list[float], num_subtasks: int,
                    success_distance: float = SUCCESS_DISTANCE, subtask_radius: float = 1.0,
                    reference_step: float = 0.25) -> EpisodeMetrics:
    """Metrics of one episode.

    positions_xz : (T + 1, 2) agent positions, start first.
    distances_to_goal : (T + 1,) geodesic distance of each position to the final goal.
    stopped : the agent ended the episode itself (not the step limit).
    shortest : geodesic start–goal distance d* (m).
    reference_xz : (n, 2) the reference path.
    subtask_end_distances : per finished sub-task, the agent's distance to its end when it ended.
    """
    ne = float(distances_to_goal[-1])
    success = float(stopped and ne <= success_distance)
    length = path_length(positions_xz)
    spl = success * shortest / max(shortest, length) if max(shortest, length) > 0 else success
    n = ndtw(dedupe(positions_xz), densify(reference_xz, reference_step), success_distance)
    subtask = [float(d <= subtask_radius) for d in subtask_end_distances[:num_subtasks]]
    subtask += [0.0] * (num_subtasks - len(subtask))
    return EpisodeMetrics(success, float(spl), ne, float(np.min(distances_to_goal) <= success_distance), n,
                          success * n, length, len(positions_xz) - 1, tuple(subtask))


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

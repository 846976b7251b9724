"""Ray–triangle hit parameters recomputed in double precision (numba), from the face Embree
reports: the part of a ray cast that must not depend on which Embree build or CPU ran it.

Embree answers *which* face a ray meets first; *where* it meets it (the ray parameter ``t``
and the barycentric ``u``, ``v``) it computes in float32 with kernels chosen for the CPU at
run time (SSE4.2, AVX2, AVX-512) and rewritten between releases, so their last bits differ
between machines and embreex versions (``1.0`` on one, ``0.99999994`` on another), and a
last bit is enough to move a floor height, a depth test or a texel. Here each hit is
recomputed by the Möller–Trumbore formulas in IEEE double arithmetic, in a fixed order
with no fused multiply-adds (no fastmath), from the float32 triangle and ray Embree was
given, then rounded once to float32. The result depends only on the face, the triangle
and the ray.

Which face is met first is a CPU matter only where a ray meets an edge or a vertex that
two faces share (a floor meeting a wall along a line: AVX2 Embree answered the wall,
AVX-512 Embree the floor, and the pixel's colour changed). So a hit whose refined
barycentric coordinates lie within :data:`EDGE_EPSILON` of its face's boundary is decided
again here, in double precision, among the faces that come within :data:`NEAR` of the hit
point (a uniform grid over the faces' boxes, :class:`FaceGrid`, finds them): the nearest
face the ray meets (boundary included, within the same margin), of faces as near within
:data:`TIE`, the highest index. That answer is a function of the ray and the triangles
alone, whichever of the touching faces Embree reported. What is left to the CPU is a ray
that grazes a silhouette edge with nothing touching it: one kernel may count the graze as
a hit, the other pass by to what lies behind, and the graze is never seen here.

Imported lazily, like :mod:`a2data.lineofsight`; :data:`a2data.executors.PRELOAD` loads it
before a build's workers fork.
"""

from __future__ import annotations

import numpy as np
from numba import njit, types

F4, F8, I4 = types.float32, np.float64, types.int32
# F8(x) widens a float32 to double (numba's float() keeps a float32 a float32).
_TRIANGLES = types.Array(F4, 3, "C", readonly=True)
"""(m, 3, 3) float32 triangle soup, the array Embree was given."""
_RAYS = types.Array(F4, 2, "C", readonly=True)
"""(k, 3) or (1, 3) float32."""
_OUT = types.Array(F4, 1, "C")
_OUT_IDS = types.Array(I4, 1, "C")

EDGE_EPSILON = 1e-5
"""Barycentric margin (a fraction of the face) within which a hit counts as on an edge and
is decided again among the faces near it; Embree's float32 tests err by about 1e-7."""
TIE = 1e-7
"""Relative difference of ray parameters within which two faces are met at once."""
NEAR = 1e-3
"""Distance (scene units: metres) from an edge hit within which faces are candidates; the
faces met at once lie within ~1e-5 of it."""


@njit(cache=True)
def _solve(triangles, face, ox, oy, oz, dx, dy, dz):
    """(det, t, u, v) in double of the ray o + t·d against ``face`` (Möller–Trumbore)."""
    ax, ay, az = F8(triangles[face, 0, 0]), F8(triangles[face, 0, 1]), F8(triangles[face, 0, 2])
    e1x = F8(triangles[face, 1, 0]) - ax
    e1y = F8(triangles[face, 1, 1]) - ay
    e1z = F8(triangles[face, 1, 2]) - az
    e2x = F8(triangles[face, 2, 0]) - ax
    e2y = F8(triangles[face, 2, 1]) - ay
    e2z = F8(triangles[face, 2, 2]) - az
    # p = d × e2, det = e1 · p
    px = dy * e2z - dz * e2y
    py = dz * e2x - dx * e2z
    pz = dx * e2y - dy * e2x
    det = e1x * px + e1y * py + e1z * pz
    if det == 0.0:
        return 0.0, 0.0, 0.0, 0.0
    sx = ox - ax
    sy = oy - ay
    sz = oz - az
    # q = s × e1; u = (s · p) / det, v = (d · q) / det, t = (e2 · q) / det
    qx = sy * e1z - sz * e1y
    qy = sz * e1x - sx * e1z
    qz = sx * e1y - sy * e1x
    t = (e2x * qx + e2y * qy + e2z * qz) / det
    return det, t, (sx * px + sy * py + sz * pz) / det, (dx * qx + dy * qy + dz * qz) / det


class FaceGrid:
    """The faces of a triangle soup by cell of a uniform grid: each face is listed in every
    cell its bounding box, grown by :data:`NEAR`, overlaps, so the faces within
    :data:`NEAR` of a point are all listed in the point's cell. Cells are about as many as
    faces (at most 256 a side)."""

    def __init__(self, triangles: np.ndarray) -> None:
        corners = triangles.reshape(-1, 3).astype(np.float64)
        lo, hi = (corners.min(axis=0) - NEAR, corners.max(axis=0) + NEAR) if len(corners) else (np.zeros(3), np.ones(3))
        extent = np.maximum(hi - lo, 1e-6)
        cell = max(float(np.prod(extent) / max(len(triangles), 1)) ** (1 / 3), float(extent.max()) / 256)
        self.lo = lo
        self.inverse_cell = 1.0 / cell
        self.dims = np.minimum(np.ceil(extent / cell).astype(np.int64), 256).clip(1)
        self.starts, self.faces = _fill_grid(triangles, self.lo, self.inverse_cell, self.dims)


@njit(cache=True)
def _cell_range(value_lo, value_hi, lo, inverse_cell, dim):
    first = int(np.floor((value_lo - lo) * inverse_cell))
    last = int(np.floor((value_hi - lo) * inverse_cell))
    return max(first, 0), min(last, dim - 1)


@njit(cache=True)
def _face_cells(triangles, face, lo, inverse_cell, dims):
    """(3, 2) first and last cell along each axis of the face's box grown by :data:`NEAR`."""
    r = np.empty((3, 2), np.int64)
    for axis in range(3):
        a = min(F8(triangles[face, 0, axis]), F8(triangles[face, 1, axis]), F8(triangles[face, 2, axis]))
        b = max(F8(triangles[face, 0, axis]), F8(triangles[face, 1, axis]), F8(triangles[face, 2, axis]))
        r[axis, 0], r[axis, 1] = _cell_range(a - NEAR, b + NEAR, lo[axis], inverse_cell, dims[axis])
    return r


@njit(cache=True)
def _fill_grid(triangles, lo, inverse_cell, dims):
    """CSR lists (starts (cells + 1,), faces) of :class:`FaceGrid`: count, then fill."""
    cells = dims[0] * dims[1] * dims[2]
    starts = np.zeros(cells + 1, np.int64)
    for face in range(triangles.shape[0]):
        r = _face_cells(triangles, face, lo, inverse_cell, dims)
        for x in range(r[0, 0], r[0, 1] + 1):
            for y in range(r[1, 0], r[1, 1] + 1):
                for z in range(r[2, 0], r[2, 1] + 1):
                    starts[(x * dims[1] + y) * dims[2] + z + 1] += 1
    for c in range(cells):
        starts[c + 1] += starts[c]
    faces = np.empty(starts[cells], np.int32)
    cursor = starts[:cells].copy()
    for face in range(triangles.shape[0]):
        r = _face_cells(triangles, face, lo, inverse_cell, dims)
        for x in range(r[0, 0], r[0, 1] + 1):
            for y in range(r[1, 0], r[1, 1] + 1):
                for z in range(r[2, 0], r[2, 1] + 1):
                    c = (x * dims[1] + y) * dims[2] + z
                    faces[cursor[c]] = face
                    cursor[c] += 1
    return starts, faces


@njit(cache=True)
def _met(triangles, face, ox, oy, oz, dx, dy, dz):
    """The ray parameter at which the ray meets ``face``, boundary included within
    :data:`EDGE_EPSILON`; ``inf`` if it does not (or runs parallel to it)."""
    det, t, u, v = _solve(triangles, face, ox, oy, oz, dx, dy, dz)
    if det == 0.0 or t <= 0.0 or u < -EDGE_EPSILON or v < -EDGE_EPSILON or u + v > 1.0 + EDGE_EPSILON:
        return np.inf
    return t


@njit(cache=True)
def _first_face(triangles, starts, cell_faces, lo, inverse_cell, dims, ox, oy, oz, dx, dy, dz, t_hit):
    """Of the faces listed in the cell of the hit point ``o + t_hit·d``, the one the ray
    meets first (edges included, :func:`_met`); of faces met within :data:`TIE` of that,
    the highest index (a scene's objects come after the shell they stand in, so a rug's
    face wins over the floor beneath it); −1 if none."""
    point = (ox + t_hit * dx, oy + t_hit * dy, oz + t_hit * dz)
    c = 0
    for axis in range(3):
        k = min(max(int(np.floor((point[axis] - lo[axis]) * inverse_cell)), 0), dims[axis] - 1)
        c = c * dims[axis] + k
    best, best_t = -1, np.inf
    for item in range(starts[c], starts[c + 1]):
        t = _met(triangles, cell_faces[item], ox, oy, oz, dx, dy, dz)
        if t < best_t:
            best, best_t = cell_faces[item], t
    if best < 0:
        return best
    limit = best_t + TIE * max(best_t, 1.0)
    for item in range(starts[c], starts[c + 1]):
        face = cell_faces[item]
        if face > best and _met(triangles, face, ox, oy, oz, dx, dy, dz) <= limit:
            best = face
    return best


_STARTS = types.Array(types.int64, 1, "C", readonly=True)
_CELL_FACES = types.Array(I4, 1, "C", readonly=True)
_LO = types.Array(types.float64, 1, "C", readonly=True)
_DIMS = types.Array(types.int64, 1, "C", readonly=True)


def refine_hits(triangles, origins, directions, prim_ids, t, u, v, grid: FaceGrid | None = None) -> None:
    """Overwrite ``t``, ``u``, ``v`` (k,) of every hit (``prim_ids >= 0``) with the double
    precision solution of ``o + t·d = (1 − u − v)·p0 + u·p1 + v·p2`` rounded to float32,
    and the face of a hit on an edge (within :data:`EDGE_EPSILON`) with the one
    :func:`_first_face` picks. ``grid``: the soup's :class:`FaceGrid` (built here if not
    given). A face the ray runs parallel to (determinant 0) keeps Embree's values."""
    grid = FaceGrid(triangles) if grid is None else grid
    _refine_hits(triangles, origins, directions, prim_ids, t, u, v, grid.starts, grid.faces, grid.lo,
                 grid.inverse_cell, grid.dims)


@njit(types.void(_TRIANGLES, _RAYS, _RAYS, _OUT_IDS, _OUT, _OUT, _OUT, _STARTS, _CELL_FACES, _LO, types.float64, _DIMS),
      cache=True)
def _refine_hits(triangles, origins, directions, prim_ids, t, u, v, starts, cell_faces, lo, inverse_cell, dims):
    one_direction = directions.shape[0] == 1
    for i in range(prim_ids.shape[0]):
        face = prim_ids[i]
        if face < 0:
            continue
        j = 0 if one_direction else i
        ox, oy, oz = F8(origins[i, 0]), F8(origins[i, 1]), F8(origins[i, 2])
        dx, dy, dz = F8(directions[j, 0]), F8(directions[j, 1]), F8(directions[j, 2])
        det, ti, ui, vi = _solve(triangles, face, ox, oy, oz, dx, dy, dz)
        if det == 0.0:
            continue
        if ui < EDGE_EPSILON or vi < EDGE_EPSILON or 1.0 - ui - vi < EDGE_EPSILON:
            best = _first_face(triangles, starts, cell_faces, lo, inverse_cell, dims, ox, oy, oz, dx, dy, dz, ti)
            if best >= 0 and best != face:
                det, ti, ui, vi = _solve(triangles, best, ox, oy, oz, dx, dy, dz)
                prim_ids[i] = best
        u[i] = ui  # one rounding to float32, on the store
        v[i] = vi
        t[i] = ti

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
and the ray; a different face is chosen only where a ray meets an edge or a vertex
shared by two faces.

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
_IDS = types.Array(I4, 1, "C", readonly=True)
_OUT = types.Array(F4, 1, "C")


@njit(types.void(_TRIANGLES, _RAYS, _RAYS, _IDS, _OUT, _OUT, _OUT), cache=True)
def refine_hits(triangles, origins, directions, prim_ids, t, u, v):
    """Overwrite ``t``, ``u``, ``v`` (k,) of every hit (``prim_ids >= 0``) with the double
    precision solution of ``o + t·d = (1 − u − v)·p0 + u·p1 + v·p2`` rounded to float32.
    A face the ray runs parallel to (determinant 0) keeps Embree's values."""
    one_direction = directions.shape[0] == 1
    for i in range(prim_ids.shape[0]):
        face = prim_ids[i]
        if face < 0:
            continue
        j = 0 if one_direction else i
        dx, dy, dz = F8(directions[j, 0]), F8(directions[j, 1]), F8(directions[j, 2])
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
            continue
        sx = F8(origins[i, 0]) - ax
        sy = F8(origins[i, 1]) - ay
        sz = F8(origins[i, 2]) - az
        # q = s × e1; u = (s · p) / det, v = (d · q) / det, t = (e2 · q) / det
        qx = sy * e1z - sz * e1y
        qy = sz * e1x - sx * e1z
        qz = sx * e1y - sy * e1x
        u[i] = (sx * px + sy * py + sz * pz) / det  # one rounding to float32, on the store
        v[i] = (dx * qx + dy * qy + dz * qz) / det
        t[i] = (e2x * qx + e2y * qy + e2z * qz) / det

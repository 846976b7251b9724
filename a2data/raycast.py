"""First-hit ray queries against a triangle mesh, over a cached Embree (embreex) scene.

The one geometry service every consumer of ray casts shares: the renderer's camera
rays (:mod:`a2data.render`) and the navigable-map builder's clearance rays
(:mod:`a2data.navmap`). embreex traces rays one at a time on the calling thread
(``rtcIntersect1`` in a loop), so a query uses exactly one core; Embree's own (TBB)
worker threads only build the BVH, on the first query.

Array shapes are checked as internal invariants (``ValueError``): rays come from
the toolkit's own code, never straight from a user's file.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

#: Embree's primID for a ray that hit nothing.
MISS = -1

_embree_started = False  # an Embree scene was made in this process (its TBB threads may run)


def embree_started() -> bool:
    """Whether this process has made an Embree scene, and so started Embree's (TBB) threads:
    a process forked from it must not build Embree scenes of its own."""
    return _embree_started


@dataclass(frozen=True)
class Hits:
    """First hits of ``k`` rays: the face Embree found, the ray parameter and barycentric
    coordinates recomputed in double precision from that face (:mod:`a2data.hitrefine`),
    so that they do not depend on the Embree build or the CPU's vector unit.

    distance : (k,) float32 — ray parameter of the hit in units of the direction's
    length (undefined on a miss: test ``prim_ids``).
    prim_ids : (k,) int32 — hit face index, −1 on a miss.
    u, v : (k,) float32 — barycentric coordinates of the hit:
    ``p = (1 − u − v)·p0 + u·p1 + v·p2``.
    """

    distance: np.ndarray
    prim_ids: np.ndarray
    u: np.ndarray
    v: np.ndarray


class RayCaster:
    """First-hit ray queries against one triangle mesh, over a cached Embree scene.

    vertices : (n, 3) float, faces : (m, 3) int. A mesh without faces is allowed:
    every ray misses.
    """

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, robust: bool = False) -> None:
        vertices = np.asarray(vertices, dtype=np.float32)
        faces = np.asarray(faces, dtype=np.int32)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError(f"RayCaster vertices: expected shape (n, 3), got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            raise ValueError(f"RayCaster faces: expected shape (m, 3), got {faces.shape}")
        self.face_count = len(faces)
        self._scene = None
        self._triangles = None
        self._grid = None
        if self.face_count:
            from embreex import rtcore_scene as rtcs
            from embreex.mesh_construction import TriangleMesh

            global _embree_started
            _embree_started = True
            self._scene = rtcs.EmbreeScene(robust=robust)
            # A triangle soup (m, 3, 3): primID is then the row of ``faces``. The soup is
            # kept: each hit's t, u, v are recomputed from it (:mod:`a2data.hitrefine`).
            self._triangles = np.ascontiguousarray(vertices[faces])
            TriangleMesh(self._scene, self._triangles)
            from .hitrefine import FaceGrid

            self._grid = FaceGrid(self._triangles)  # the faces near an edge hit, decided again

    def intersect(self, origins: np.ndarray, directions: np.ndarray) -> Hits:
        """First hits of rays ``origins + t·directions``, t > 0.

        origins : (k, 3) float; directions : (k, 3) or (1, 3) float (one direction for
        every ray), any non-zero length.
        """
        origins = _rays(origins, "origins")
        directions = _rays(directions, "directions")
        if len(directions) not in (1, len(origins)):
            raise ValueError(f"directions: expected 1 or {len(origins)} rows, got {len(directions)}")
        k = len(origins)
        if self._scene is None or k == 0:
            return Hits(
                np.full(k, np.inf, np.float32), np.full(k, MISS, np.int32), np.zeros(k, np.float32), np.zeros(k, np.float32)
            )
        result = self._scene.run(origins, directions, output=1)
        prim_ids = np.array(result["primID"], dtype=np.int32)  # a copy: an edge hit may be given another face
        distance, u, v = (np.array(result[name], dtype=np.float32) for name in ("tfar", "u", "v"))
        from .hitrefine import refine_hits

        refine_hits(self._triangles, origins, directions, prim_ids, distance, u, v, self._grid)
        return Hits(distance, prim_ids, u, v)

    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Metric distance to the first hit and the hit face of each ray.

        origins : (k, 3) float; directions : (k, 3) or (1, 3) float, any non-zero length.
        Returns ``distance`` (k,) float32 in metres (inf on a miss) and ``prim_ids``
        (k,) int32 (−1 on a miss).

        >>> import trimesh
        >>> box = trimesh.creation.box((2.0, 2.0, 2.0))
        >>> d, f = RayCaster(box.vertices, box.faces).cast([[0, 0, 0], [0, 5, 0]], [[0, -2, 0], [0, 2, 0]])
        >>> d.tolist(), bool(f[0] >= 0), int(f[1])
        ([1.0, inf], True, -1)
        >>> RayCaster(box.vertices, box.faces).cast(np.zeros((0, 3)), np.zeros((0, 3)))[0].shape
        (0,)
        """
        directions = _rays(directions, "directions")
        if len(directions) and not np.all(np.any(directions != 0, axis=1)):
            raise ValueError("directions: every ray needs a non-zero direction")
        hits = self.intersect(origins, directions)
        length = np.linalg.norm(directions, axis=1).astype(np.float32)
        distance = np.where(hits.prim_ids == MISS, np.float32(np.inf), hits.distance * length)
        return distance, hits.prim_ids


def _rays(array: np.ndarray, name: str) -> np.ndarray:
    """(k, 3) float32 C-contiguous copy-if-needed of a ray array (what embreex takes)."""
    rays = np.ascontiguousarray(np.asarray(array, dtype=np.float32))
    if rays.ndim != 2 or rays.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (k, 3), got {rays.shape}")
    return rays

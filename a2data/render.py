"""Ray-cast rendering of a :class:`~a2data.scenes.Scene` with Embree (embreex).

One camera ray per pixel through a pinhole camera (OpenGL convention: the camera
looks along −Z, +Y up, +X right); image row 0 is the top of the image and column 0
its left. The per-pixel ray directions are built once per camera and have a
camera-frame z component of exactly −1, so Embree's hit parameter ``tfar`` *is* the
z-depth along the optical axis, with no per-ray normalisation.

:class:`Renderer` adds the camera rays and the colour lookup to a
:class:`~a2data.raycast.RayCaster` (the Embree scene, shared with the
navigable-map builder's clearance rays); a batch of poses goes to Embree a few
poses per call (:attr:`RenderConfig.max_rays_per_call`). A renderer built and used
before a ``fork`` keeps working in the children (checked with a ``multiprocessing``
fork pool: identical images).

Colour of a hit, following the precedence in :class:`~a2data.scenes.Scene`:
texture (nearest texel, wrap-around, glTF ``v`` up) times the interpolated vertex
colours / 255 when the scene has them (glTF ``COLOR_0``), else interpolated vertex
colours, else the face colour, else :attr:`RenderConfig.default_color`.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .agent import AgentConfig
from .agent import world_from_camera as agent_world_from_camera
from .errors import InputError
from .raycast import MISS, RayCaster
from .scenes.meshio import face_normals
from .scenes.model import Scene

SHADING_MODES = ("none", "lambert")

#: How far the 3×3 block of a pose may be from orthonormal (max |RᵀR − I|).
ROTATION_TOLERANCE = 1e-4


@dataclass(frozen=True)
class RenderConfig:
    """How hits become pixels."""

    background: tuple[int, int, int] = (0, 0, 0)
    """RGB of pixels whose ray hits nothing."""
    shading: str = "none"
    """``"none"``: the scene colours are shown as they are (they already carry baked
    shading); ``"lambert"``: colours are scaled by a headlight term
    ``ambient + (1 − ambient)·|cos(angle between ray and face normal)|``."""
    ambient: float = 0.35
    """Light that reaches faces seen edge-on under ``"lambert"`` shading (0–1)."""
    default_color: tuple[int, int, int] = (160, 160, 160)
    """RGB of faces without texture, vertex colours or face colours."""
    max_rays_per_call: int = 1 << 15
    """Largest number of rays handed to Embree at once (whole poses; at least one).
    Bigger batches are split so the ray and hit arrays (≈ 60 bytes a ray) stay in
    cache: on a generated house, 1–2 poses of 128×128 per call measured ~20 % faster
    than 4 and ~30 % faster than 32."""
    robust: bool = False
    """Build the Embree scene with ``RTC_SCENE_FLAG_ROBUST`` (avoids optimisations
    that lose accuracy; about 25 % slower). Embree's triangle test is watertight
    without it: 16 M rays in closed test houses leaked no pixel either way."""

    def __post_init__(self) -> None:
        for name in ("background", "default_color"):
            value = tuple(int(c) for c in getattr(self, name))
            if len(value) != 3 or not all(0 <= c <= 255 for c in value):
                raise InputError(f"RenderConfig.{name}: expected three integers in 0..255, got {getattr(self, name)!r}")
            object.__setattr__(self, name, value)
        if self.shading not in SHADING_MODES:
            raise InputError(f"RenderConfig.shading: expected one of {SHADING_MODES}, got {self.shading!r}")
        if not 0.0 <= self.ambient <= 1.0:
            raise InputError(f"RenderConfig.ambient: expected a value in [0, 1], got {self.ambient}")
        if self.max_rays_per_call <= 0:
            raise InputError(f"RenderConfig.max_rays_per_call: expected > 0, got {self.max_rays_per_call}")


@dataclass(frozen=True)
class RenderOutput:
    """Images of ``n`` poses.

    rgb : (n, H, W, 3) uint8.
    depth : (n, H, W) float32 — z-depth along the optical axis (m), 0 where nothing was hit.
    object_ids : (n, H, W) int32 — ``scene.face_object_ids`` of the hit face, −1 where nothing was hit.
    hit : (n, H, W) bool — the pixel's ray hit a face.
    """

    rgb: np.ndarray
    depth: np.ndarray
    object_ids: np.ndarray
    hit: np.ndarray

    def __len__(self) -> int:
        return len(self.rgb)


def camera_ray_directions(agent: AgentConfig) -> np.ndarray:
    """(H·W, 3) float32 camera-frame ray through each pixel centre, row-major, row 0 at
    the top; each has z = −1, so the hit parameter of a ray is its z-depth.

    Pixel (r, c) looks along ``((c + ½ − W/2)/f, −(r + ½ − H/2)/f, −1)``.
    """
    f = agent.focal_length_px
    cols = (np.arange(agent.image_width) + 0.5 - agent.image_width / 2) / f
    rows = -(np.arange(agent.image_height) + 0.5 - agent.image_height / 2) / f
    x, y = np.meshgrid(cols, rows)
    directions = np.stack([x, y, -np.ones_like(x)], axis=-1).reshape(-1, 3)
    return np.ascontiguousarray(directions, dtype=np.float32)


def _corner_tables(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-face corner attributes (m, 3, d) → ``(a0, a1 − a0, a2 − a0)``, each (d, m) float32
    C-contiguous (one row per attribute): the form :func:`_interpolate` gathers fastest."""
    corners = corners.astype(np.float32)
    return (
        np.ascontiguousarray(corners[:, 0].T),
        np.ascontiguousarray((corners[:, 1] - corners[:, 0]).T),
        np.ascontiguousarray((corners[:, 2] - corners[:, 0]).T),
    )


def _interpolate(tables: tuple[np.ndarray, np.ndarray, np.ndarray], faces: np.ndarray, u, v) -> list[np.ndarray]:
    """Barycentric interpolation ``(1 − u − v)·a0 + u·a1 + v·a2 = a0 + u·(a1 − a0) + v·(a2 − a0)``
    on ``faces`` (k,) intp at ``u``, ``v`` (k,), from :func:`_corner_tables`: d arrays (k,), one
    per attribute (1-D gathers and arithmetic: numpy's loops over rows of 2 or 3 cost more)."""
    base, edge1, edge2 = tables
    out = []
    for b, e1, e2 in zip(base, edge1, edge2):
        value = np.take(b, faces)
        value += u * np.take(e1, faces)
        value += v * np.take(e2, faces)
        out.append(value)
    return out


#: Face kinds of :class:`_Shader`.
FLAT, INTERPOLATED, TEXTURED = 0, 1, 2


class _Shader:
    """Per-face colour tables of a scene, built once; turns hits into RGB.

    Every per-face table has one extra last row for "no hit", so Embree's primID −1
    indexes it directly and misses need no mask: background colour, object id −1,
    flat. Colours move as 3-byte items (``V3`` views) where no arithmetic is needed:
    a 1-D gather of those is ~4× faster than gathering (k, 3) rows.
    """

    def __init__(self, scene: Scene, config: RenderConfig) -> None:
        m = len(scene.faces)
        self.config = config
        background = np.asarray(config.background, np.float32)
        if scene.face_colors is not None:
            flat = scene.face_colors.astype(np.float32)
        else:
            flat = np.tile(np.asarray(config.default_color, np.float32), (m, 1))
        kind = np.full(m, FLAT, np.int8)
        self.corner_colors = None  # _corner_tables of (m + 1, 3, 3) corner colours
        if scene.vertex_colors is not None:
            corners = scene.vertex_colors[scene.faces].astype(np.float32)  # (m, 3, 3)
            flat = corners[:, 0].copy()
            # A face whose three corners agree is flat and skips the interpolation.
            kind[np.any(corners != corners[:, :1], axis=(1, 2))] = INTERPOLATED
            miss = np.tile(background, (1, 3, 1))
            self.corner_colors = _corner_tables(np.concatenate([corners, miss]))
        self.has_textures = scene.face_material is not None and scene.uv is not None and len(scene.textures) > 0
        if self.has_textures:
            textured = scene.face_material >= 0
            kind[textured] = TEXTURED
            # All textures as one texel array, texture t from row offset[t]: every
            # textured hit is looked up in one gather, however many textures.
            self.texels_rgb = np.ascontiguousarray(np.concatenate([t.reshape(-1, 3) for t in scene.textures]))
            self.texels = self.texels_rgb.view("V3").reshape(-1)  # (Σ h·w,)
            shapes = np.array([t.shape[:2] for t in scene.textures], np.int64)  # (t, 2) h, w
            offsets = np.concatenate([[0], np.cumsum(shapes.prod(axis=1))[:-1]])
            material = np.append(np.where(textured, scene.face_material, 0), 0)  # (m + 1,)
            self.texel_offset = offsets[material]  # (m + 1,) int64
            self.texture_height = shapes[material, 0].astype(np.int32)  # (m + 1,)
            self.texture_width = shapes[material, 1].astype(np.int32)
            # Corner uvs in texel units (column, row) of the face's texture; glTF v
            # points up the image and row 0 is the top, hence row = (1 − v)·h.
            uv = np.concatenate([scene.uv[scene.faces], np.zeros((1, 3, 2), np.float32)]).astype(np.float64)
            columns = uv[..., 0] * self.texture_width[:, None]
            rows = (1.0 - uv[..., 1]) * self.texture_height[:, None]
            self.corner_texel = _corner_tables(np.stack([columns, rows], axis=-1))
        self.kind = np.append(kind, np.int8(FLAT))  # (m + 1,)
        self.any_varying = bool(np.any(kind != FLAT))
        self.flat = np.concatenate([flat, background[None]])  # (m + 1, 3) float32
        self.flat_u8 = np.ascontiguousarray(_to_uint8(self.flat))  # (m + 1, 3)
        self.flat_rgb = self.flat_u8.view("V3").reshape(-1)  # (m + 1,)
        self.object_ids = np.append(scene.face_object_ids, np.int32(MISS))  # (m + 1,)
        # The compiled unlit lookup's tables (:func:`a2data.shade.shade_unlit`), a 1-column
        # stand-in for those the scene lacks.
        empty3, empty2 = np.zeros((3, 1), np.float32), np.zeros((2, 1), np.float32)
        corner = self.corner_colors or (empty3, empty3, empty3)
        if self.has_textures:
            texel = (*self.corner_texel, self.texture_height, self.texture_width, self.texel_offset, self.texels_rgb)
        else:
            texel = (empty2, empty2, empty2, np.ones(1, np.int32), np.ones(1, np.int32), np.zeros(1, np.int64),
                     np.zeros((1, 3), np.uint8))
        self._unlit_tables = (self.kind, self.flat_u8, self.corner_colors is not None, *corner, self.has_textures, *texel)
        self.normals = None  # (m + 1, 3) float32 unit face normals, for "lambert"
        if config.shading == "lambert":
            normals, _ = face_normals(scene.vertices, scene.faces)
            self.normals = np.concatenate([normals, np.zeros((1, 3))]).astype(np.float32)

    def shade(self, prim_ids: np.ndarray, u: np.ndarray, v: np.ndarray, directions: np.ndarray, out: np.ndarray) -> None:
        """Write into ``out`` (k, 3) uint8 (C-contiguous) the colours of rays that hit
        faces ``prim_ids`` (k,) (−1: miss, background) at barycentrics ``u``, ``v``
        (k,); ``directions`` (k, 3) world ray directions (only read by ``lambert``).

        Unlit, flat colours alone are one gather of 3-byte items; textures and vertex
        colours go through the compiled lookup (:func:`a2data.shade.shade_unlit`, the same
        float32 arithmetic as :meth:`_colors`, to the bit); ``lambert`` shades every ray
        with :meth:`_colors` and the headlight term."""
        if self.normals is None:
            if not self.any_varying:
                np.take(self.flat_rgb, prim_ids.astype(np.intp), out=out.view("V3").reshape(-1))
                return
            from .shade import shade_unlit

            shade_unlit(np.ascontiguousarray(prim_ids, np.int32), np.ascontiguousarray(u, np.float32),
                        np.ascontiguousarray(v, np.float32), *self._unlit_tables, out)
            return
        prim_ids = prim_ids.astype(np.intp)  # gathers with intp indices skip a conversion each
        colors = self._colors(prim_ids, u, v, np.take(self.kind, prim_ids))
        d = directions
        cosine = np.abs(np.einsum("kj,kj->k", np.take(self.normals, prim_ids, axis=0), d)) / np.linalg.norm(d, axis=1)
        light = self.config.ambient + (1.0 - self.config.ambient) * cosine
        light[prim_ids == MISS] = 1.0  # the background is not lit
        colors *= light[:, None]
        out[:] = _to_uint8(colors)

    def _colors(self, faces: np.ndarray, u: np.ndarray, v: np.ndarray, kind: np.ndarray) -> np.ndarray:
        """(s, 3) float32 colours of hits on ``faces`` (s,) (−1: miss) of ``kind`` (s,)
        at barycentrics ``u``, ``v`` (s,)."""
        if self.corner_colors is not None:
            colors = np.stack(_interpolate(self.corner_colors, faces, u, v), axis=-1)
        else:
            colors = np.take(self.flat, faces, axis=0)
        if self.has_textures:
            textured = np.flatnonzero(kind == TEXTURED)
            if len(textured):
                index = self._texel_index(faces[textured], u[textured], v[textured])
                texel = self.texels[index].view(np.uint8).reshape(-1, 3).astype(np.float32)
                if self.corner_colors is not None:
                    texel *= colors[textured] * np.float32(1 / 255)  # glTF COLOR_0 multiplies the base colour
                colors[textured] = texel
        return colors

    def _texel_index(self, faces: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
        """(s,) index into ``texels`` of the nearest texel under hits on textured
        ``faces`` (s,) at barycentrics ``u``, ``v`` (s,)."""
        column, row = _interpolate(self.corner_texel, faces, u, v)
        h, w = np.take(self.texture_height, faces), np.take(self.texture_width, faces)
        cols = np.floor(column).astype(np.int32) % w  # nearest texel, wrap-around
        rows = np.floor(row).astype(np.int32) % h
        return np.take(self.texel_offset, faces) + rows * w + cols


def _to_uint8(colors: np.ndarray) -> np.ndarray:
    """(k, 3) float colours in [0, 255] → uint8, rounded to nearest."""
    return np.clip(np.rint(colors), 0, 255).astype(np.uint8)


class Renderer:
    """RGB, depth and object-id images of a scene seen by the agent's camera.

    The Embree scene, the per-face colour tables and the camera-frame ray directions
    are built once; :meth:`render` traces every pose of a batch in one Embree call
    (split by :attr:`RenderConfig.max_rays_per_call`).
    """

    def __init__(self, scene: Scene, agent: AgentConfig = AgentConfig(), config: RenderConfig = RenderConfig()) -> None:
        self.scene = scene
        self.agent = agent
        self.config = config
        self.caster = RayCaster(scene.vertices, scene.faces, robust=config.robust)
        self.directions_in_camera = camera_ray_directions(agent)  # (H·W, 3)
        self._shader = _Shader(scene, config)

    @property
    def image_shape(self) -> tuple[int, int]:
        """(H, W) of the rendered images."""
        return self.agent.image_height, self.agent.image_width

    def render_agent(self, positions: np.ndarray, yaws: np.ndarray) -> RenderOutput:
        """Images of an agent with feet at ``positions`` (n, 3) and headings ``yaws`` (n,)
        rad (yaw 0 looks along −Z); the camera sits ``agent.camera_height`` above the feet."""
        positions = np.asarray(positions, dtype=np.float64).reshape(-1, 3)
        yaws = np.asarray(yaws, dtype=np.float64).reshape(-1)
        if len(yaws) != len(positions):
            raise ValueError(f"render_agent: {len(positions)} positions but {len(yaws)} yaws")
        poses = np.empty((len(positions), 4, 4))
        for i, (position, yaw) in enumerate(zip(positions, yaws)):
            poses[i] = agent_world_from_camera(position, float(yaw), self.agent.camera_height)
        return self.render(poses)

    def trace_agent(self, position: np.ndarray, yaw: float) -> PoseTrace:
        """The camera rays of one agent pose (feet at ``position`` (3,), heading ``yaw``
        rad), to be traced row by row and shaded by the returned :class:`PoseTrace`."""
        pose = agent_world_from_camera(np.asarray(position, np.float64).reshape(3), float(yaw), self.agent.camera_height)
        return PoseTrace(self, pose[None])

    def render(self, world_from_camera: np.ndarray) -> RenderOutput:
        """Images of camera poses ``world_from_camera`` (n, 4, 4) or (4, 4) (rigid,
        OpenGL convention); a single pose still gives a batch of one."""
        poses = np.asarray(world_from_camera, dtype=np.float64)
        if poses.shape == (4, 4):
            poses = poses[None]
        if poses.ndim != 3 or poses.shape[1:] != (4, 4):
            raise ValueError(f"world_from_camera: expected shape (n, 4, 4) or (4, 4), got {poses.shape}")
        rotations = poses[:, :3, :3]
        gram = np.einsum("nji,njk->nik", rotations, rotations)
        if not np.allclose(gram, np.eye(3), atol=ROTATION_TOLERANCE):
            raise ValueError("world_from_camera: the 3×3 block of every pose must be a rotation (no scale or shear)")
        h, w = self.image_shape
        n, pixels = len(poses), h * w
        rgb = np.empty((n, pixels, 3), np.uint8)
        depth = np.empty((n, pixels), np.float32)
        ids = np.empty((n, pixels), np.int32)
        hit = np.empty((n, pixels), bool)
        step = max(1, self.config.max_rays_per_call // pixels)
        for start in range(0, n, step):
            chunk = slice(start, min(n, start + step))
            self._render_chunk(poses[chunk], rgb[chunk], depth[chunk], ids[chunk], hit[chunk])
        return RenderOutput(rgb.reshape(n, h, w, 3), depth.reshape(n, h, w), ids.reshape(n, h, w), hit.reshape(n, h, w))

    def _render_chunk(self, poses, rgb, depth, ids, hit) -> None:
        """Fill the (c, H·W, …) output views of poses (c, 4, 4) from one Embree call."""
        origins, directions = self._rays(poses)
        hits = self.caster.intersect(origins, directions)
        prim_ids = hits.prim_ids
        hit_flat = hit.reshape(-1)
        np.not_equal(prim_ids, MISS, out=hit_flat)
        # tfar is the z-depth because camera rays have z = −1 (see module docstring).
        depth_flat = depth.reshape(-1)
        depth_flat[:] = 0
        np.copyto(depth_flat, hits.distance, where=hit_flat)
        np.take(self._shader.object_ids, prim_ids, out=ids.reshape(-1))
        self._shader.shade(prim_ids, hits.u, hits.v, directions, out=rgb.reshape(-1, 3))

    def _rays(self, poses: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World ray origins and directions (c·H·W, 3) float32 of poses (c, 4, 4), pose-major."""
        pixels = self.directions_in_camera.shape[0]
        rotations = poses[:, :3, :3].astype(np.float32)
        # (c·H·W, 3): d_world = R · d_camera, batched as d_camera @ Rᵀ.
        directions = np.matmul(self.directions_in_camera, rotations.transpose(0, 2, 1)).reshape(-1, 3)
        origins = np.repeat(poses[:, :3, 3].astype(np.float32), pixels, axis=0)
        return origins, directions


class PoseTrace:
    """The camera rays of one pose, traced some image rows at a time (:meth:`trace_rows`)
    and shaded once every row is traced (:meth:`rgb`): a caller that judges the view by its
    hits alone (a goal view showing a wall) can stop part-way and never shade it.

    Every ray is traced on its own (one Embree query per ray), so the rows traced and their
    order change nothing: the image equals :meth:`Renderer.render`'s of the same pose.
    """

    def __init__(self, renderer: Renderer, poses: np.ndarray) -> None:
        self._renderer = renderer
        self.height, self.width = renderer.image_shape
        origins, directions = renderer._rays(poses)
        shape = (self.height, self.width)
        self._origins = origins  # (H·W, 3), one origin repeated: any k rows of it serve k rows
        self._directions = directions.reshape(*shape, 3)
        self._prim_ids = np.full(shape, MISS, np.int32)
        self._distance = np.zeros(shape, np.float32)
        self._u = np.zeros(shape, np.float32)
        self._v = np.zeros(shape, np.float32)
        self._traced = np.zeros(self.height, bool)

    @property
    def complete(self) -> bool:
        """Every row is traced."""
        return bool(self._traced.all())

    def trace_rows(self, rows: slice) -> tuple[np.ndarray, np.ndarray]:
        """Trace the image rows ``rows`` (a slice; none traced before), whole rows of at most
        :attr:`RenderConfig.max_rays_per_call` rays per Embree call; returns their pixels'
        ``hit`` (k·W,) bool and z-depth (k·W,) float32 (m; 0 where nothing was hit)."""
        if self._traced[rows].any():
            raise ValueError(f"PoseTrace.trace_rows: rows {rows} are traced already")
        self._traced[rows] = True
        directions = self._directions[rows].reshape(-1, 3)
        step = max(1, self._renderer.config.max_rays_per_call // self.width) * self.width
        parts = [self._renderer.caster.intersect(self._origins[: len(d)], d)
                 for d in (directions[k:k + step] for k in range(0, len(directions), step))]
        prim_ids, distance, u, v = (np.concatenate([getattr(h, name) for h in parts]) if len(parts) > 1
                                    else getattr(parts[0], name) for name in ("prim_ids", "distance", "u", "v"))
        block = (-1, self.width)
        self._prim_ids[rows], self._distance[rows] = prim_ids.reshape(block), distance.reshape(block)
        self._u[rows], self._v[rows] = u.reshape(block), v.reshape(block)
        hit = prim_ids != MISS
        # tfar is the z-depth because camera rays have z = −1 (see module docstring).
        return hit, np.where(hit, distance, np.float32(0))

    def rgb(self) -> np.ndarray:
        """(H, W, 3) uint8 image, tracing the rows not traced yet first."""
        for rows in _row_slices(np.flatnonzero(~self._traced)):
            self.trace_rows(rows)
        out = np.empty((self.height * self.width, 3), np.uint8)
        self._renderer._shader.shade(self._prim_ids.reshape(-1), self._u.reshape(-1), self._v.reshape(-1),
                                     self._directions.reshape(-1, 3), out=out)
        return out.reshape(self.height, self.width, 3)


def _row_slices(rows: np.ndarray) -> list[slice]:
    """Increasing row indices as few slices: one when they are evenly spaced (all rows, every
    other row, …), else one per run of consecutive rows."""
    if len(rows) == 0:
        return []
    steps = np.diff(rows)
    if len(rows) == 1 or (steps == steps[0]).all():
        step = int(steps[0]) if len(rows) > 1 else 1
        return [slice(int(rows[0]), int(rows[-1]) + 1, step)]
    breaks = np.flatnonzero(steps != 1) + 1
    return [slice(int(run[0]), int(run[-1]) + 1) for run in np.split(rows, breaks)]

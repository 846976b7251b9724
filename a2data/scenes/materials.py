"""Appearance of generated scenes: procedural textures, baked shading, box-mapped UVs.

Textures are small seamless ``(s, s, 3) uint8`` images (they wrap at every edge,
so box-mapped UVs may run past 1). Shading is baked: a face's brightness is a
half-Lambert term of its normal against one fixed light, so walls of different
orientation, floors (bright) and ceilings (dim) differ and rendered views show
shape and depth without any lighting at render time.
"""

from __future__ import annotations

import numpy as np

from .meshio import triangle_normals_and_areas

PLANKS_PER_TILE = 4
"""Wooden floor planks across one texture repeat."""
TILES_PER_TILE = 4
"""Ceramic tiles along each side of one texture repeat."""
STRIPES_PER_TILE = 8
"""Wallpaper stripes across one texture repeat."""
GROUT_PX = 1
"""Grout / plank-seam line width in pixels."""
SEAM_DARKEN = 0.6
"""Brightness factor of plank seams."""
GROUT_FACTOR = 1.12
"""Brightness factor of tile grout (lighter than the tiles)."""
STRIPE_CONTRAST = 0.12
"""Relative brightness difference of alternate wallpaper stripes."""

# Base colours (RGB 0-255) per texture family; a room draws one of each list.
WOOD_COLOURS = ((196, 154, 108), (150, 105, 66), (120, 82, 52), (210, 180, 140), (165, 120, 80))
TILE_COLOURS = ((225, 225, 220), (190, 200, 205), (170, 175, 160), (215, 205, 185), (150, 160, 170))
CARPET_COLOURS = ((140, 120, 110), (110, 125, 140), (150, 140, 120), (120, 135, 115), (160, 130, 135))
WALL_COLOURS = ((235, 228, 215), (215, 225, 230), (230, 215, 200), (205, 220, 205), (240, 235, 225), (225, 210, 215))
CEILING_COLOUR = (242, 240, 235)
EXTERIOR_COLOUR = (170, 168, 160)
"""Flat colour of untextured structure faces (outside of exterior walls, slab edges)."""

FLOOR_KINDS = {
    "bedroom": ("carpet", "wood"),
    "living room": ("wood",),
    "dining room": ("wood", "tiles"),
    "kitchen": ("tiles",),
    "bathroom": ("tiles",),
    "laundry": ("tiles",),
    "hallway": ("wood", "tiles"),
    "office": ("carpet", "wood"),
    "closet": ("wood", "carpet"),
    "pantry": ("tiles", "wood"),
    "wc": ("tiles",),
}
"""Floor texture families each room type draws from."""
WALL_KINDS = {"bathroom": ("tiles", "plaster"), "kitchen": ("plaster", "tiles"), "wc": ("tiles", "plaster")}
"""Wall texture families per room type; other types draw from ``DEFAULT_WALL_KINDS``."""
DEFAULT_WALL_KINDS = ("plaster", "stripes", "plaster")


def value_noise(rng: np.random.Generator, size: int, cells_u: int, cells_v: int | None = None) -> np.ndarray:
    """Seamless smooth noise: a random ``(cells_v, cells_u)`` lattice, bilinearly upsampled with wrap.

    Returns (size, size) float in [0, 1]; rows are v, columns u.
    """
    cells_v = cells_u if cells_v is None else cells_v
    lattice = rng.random((cells_v, cells_u))

    def axis(n: int):
        t = np.arange(size) * n / size
        i0 = np.floor(t).astype(np.int64) % n
        return i0, (i0 + 1) % n, t - np.floor(t)

    r0, r1, fr = axis(cells_v)
    c0, c1, fc = axis(cells_u)
    fr, fc = fr[:, None], fc[None, :]
    top = lattice[np.ix_(r0, c0)] * (1 - fc) + lattice[np.ix_(r0, c1)] * fc
    bottom = lattice[np.ix_(r1, c0)] * (1 - fc) + lattice[np.ix_(r1, c1)] * fc
    return top * (1 - fr) + bottom * fr


def _to_image(colour, factor: np.ndarray) -> np.ndarray:
    """(s, s) brightness factor times an RGB colour -> (s, s, 3) uint8."""
    image = np.asarray(colour, dtype=np.float64)[None, None, :] * factor[..., None]
    return np.clip(np.round(image), 0, 255).astype(np.uint8)


def wood_planks(rng: np.random.Generator, size: int, colour) -> np.ndarray:
    """Planks running along u with per-plank tint, stretched grain and dark seams and end joints."""
    band = size // PLANKS_PER_TILE
    rows = np.arange(size)
    plank = rows // band
    tint = rng.uniform(0.85, 1.1, PLANKS_PER_TILE)[plank][:, None]
    grain = 0.85 + 0.25 * value_noise(rng, size, 2, size // 2)
    factor = tint * grain
    factor[(rows % band) < GROUT_PX, :] *= SEAM_DARKEN
    joints = rng.integers(0, size, PLANKS_PER_TILE)
    for index, column in enumerate(joints):
        factor[index * band : (index + 1) * band, column : column + GROUT_PX] *= SEAM_DARKEN
    return _to_image(colour, factor)


def tiles(rng: np.random.Generator, size: int, colour) -> np.ndarray:
    """A square tile grid with light grout and slight per-tile variation."""
    step = size // TILES_PER_TILE
    idx = np.arange(size) // step
    tint = rng.uniform(0.93, 1.05, (TILES_PER_TILE, TILES_PER_TILE))[np.ix_(idx, idx)]
    factor = tint * (0.97 + 0.06 * value_noise(rng, size, 16))
    grout = (np.arange(size) % step) < GROUT_PX
    factor[grout, :] = GROUT_FACTOR
    factor[:, grout] = GROUT_FACTOR
    return _to_image(colour, factor)


def carpet(rng: np.random.Generator, size: int, colour) -> np.ndarray:
    """Fine fibre noise over a soft mottle."""
    factor = 0.82 + 0.2 * value_noise(rng, size, size // 2) + 0.1 * value_noise(rng, size, 6)
    return _to_image(colour, factor)


def plaster(rng: np.random.Generator, size: int, colour) -> np.ndarray:
    """Nearly flat paint with a low-frequency mottle."""
    factor = 0.93 + 0.06 * value_noise(rng, size, 4) + 0.03 * value_noise(rng, size, 24)
    return _to_image(colour, factor)


def stripes(rng: np.random.Generator, size: int, colour) -> np.ndarray:
    """Vertical wallpaper stripes (varying along u) with a faint mottle."""
    columns = (np.arange(size) * STRIPES_PER_TILE // size) % 2
    factor = (1.0 - STRIPE_CONTRAST * columns)[None, :] * (0.96 + 0.05 * value_noise(rng, size, 8))
    return _to_image(colour, np.broadcast_to(factor, (size, size)))


TEXTURE_FAMILIES = {"wood": (wood_planks, WOOD_COLOURS), "tiles": (tiles, TILE_COLOURS), "carpet": (carpet, CARPET_COLOURS)}


def room_textures(rng: np.random.Generator, label: str, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Unshaded (floor, wall, ceiling) textures, each (size, size, 3) uint8, for a room type."""
    floor_kinds = FLOOR_KINDS.get(label, ("wood",))
    kind = floor_kinds[rng.integers(len(floor_kinds))]
    make, colours = TEXTURE_FAMILIES[kind]
    floor = make(rng, size, colours[rng.integers(len(colours))])
    wall_kinds = WALL_KINDS.get(label, DEFAULT_WALL_KINDS)
    wall_kind = wall_kinds[rng.integers(len(wall_kinds))]
    if wall_kind == "tiles":
        wall = tiles(rng, size, TILE_COLOURS[rng.integers(len(TILE_COLOURS))])
    else:
        make_wall = stripes if wall_kind == "stripes" else plaster
        wall = make_wall(rng, size, WALL_COLOURS[rng.integers(len(WALL_COLOURS))])
    ceiling = plaster(rng, size, CEILING_COLOUR)
    return floor, wall, ceiling


def shade_factor(normals: np.ndarray, light_direction, ambient: float) -> np.ndarray:
    """Half-Lambert brightness per normal.

    normals : (m, 3) float unit vectors. Returns (m,) float in [ambient, 1]:
    ``ambient + (1 - ambient) * (n·L + 1) / 2``; every axis direction gets its own
    brightness as long as the light's components differ.
    """
    light = np.asarray(light_direction, dtype=np.float64)
    light = light / np.linalg.norm(light)
    half_lambert = (np.asarray(normals, dtype=np.float64) @ light + 1.0) / 2.0
    return ambient + (1.0 - ambient) * half_lambert


def shade_image(image: np.ndarray, factor: float) -> np.ndarray:
    """(h, w, 3) uint8 scaled by a brightness factor (baked shading)."""
    return np.clip(np.round(image.astype(np.float64) * factor), 0, 255).astype(np.uint8)


def triangle_normals(triangles: np.ndarray) -> np.ndarray:
    """Unit normals of (m, 3, 3) triangles (counter-clockwise winding faces outward); (m, 3).

    Degenerate triangles get a zero normal.
    """
    return triangle_normals_and_areas(triangles)[0]


def box_uv(triangles: np.ndarray, normals: np.ndarray, tile_size: float) -> np.ndarray:
    """Box-mapped texture coordinates per triangle corner.

    triangles : (m, 3, 3) float; normals : (m, 3). Returns (m, 3, 2) float: the two
    world coordinates orthogonal to the normal's dominant axis, over ``tile_size`` —
    (z, y) for x-facing, (x, z) for y-facing, (x, y) for z-facing faces.
    """
    axis = np.argmax(np.abs(normals), axis=1)
    pairs = np.array([[2, 1], [0, 2], [0, 1]])[axis]  # (m, 2) coordinate indices
    uv = np.take_along_axis(triangles, pairs[:, None, :].repeat(3, axis=1), axis=2)
    return uv / tile_size

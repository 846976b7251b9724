"""How procedural houses are generated (:mod:`a2data.scenes.procedural`): one
:class:`ProceduralConfig` per house, with :class:`RealLayoutConfig` for ``layout=real``.

Its own module, below the generator and the floor plan (:mod:`a2data.scenes.floorplan`),
which both read it: most of its fields shape the plan, the rest the walls, furniture and
textures. :mod:`a2data.scenes.procedural` exports these names too.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields

from ..errors import InputError
from .furniture import FurnitureConfig

MAX_ROOMS = 24
"""Most rooms per storey a config may ask for."""
MAX_FLOORS = 8
"""Most storeys a config may ask for (each is generated, meshed and mapped: 1000 would run for hours)."""
LAYOUTS = ("classic", "real")
"""Floor-plan styles (URI option ``layout``): ``classic`` is the plan every seed has
always had; ``real`` adds what real homes have and classic plans lack (see
:class:`RealLayoutConfig`)."""


@dataclass(frozen=True)
class RealLayoutConfig:
    """What ``layout=real`` adds to a plan: small rooms carved out of room corners
    (closets and walk-in wardrobes off bedrooms, en-suite bathrooms opening onto the
    bedroom and a second room, pantries off kitchens, WCs off hallways with their door
    beside the next room's, linen closets that narrow a hallway), L- and T-shaped
    hallways, and doors that may stand in a room's corner. Sizes are (low, high) on
    centrelines, (depth, width) for carved rooms: depth across the wall they open on."""

    hallway_probability: float = 0.9
    """Chance of a hallway strip (it replaces ``hallway_probability``)."""
    hallway_min_rooms: int = 4
    """Fewest rooms per storey for a hallway strip."""
    hallway_width: tuple[float, float] = (1.4, 1.7)
    """Width of the main hallway strip (m)."""
    branch_probability: float = 0.75
    """Chance of a branch off the hallway (an L when it leaves at an end, else a T)."""
    branch_end_probability: float = 0.4
    """Chance that the branch leaves at an end of the hallway (an L)."""
    branch_width: tuple[float, float] = (1.0, 1.3)
    """Width of the branch (m): narrower than the hallway it leaves."""
    branch_reach: tuple[float, float] = (0.45, 1.0)
    """Length of the branch as a fraction of the depth of the side it runs into."""
    corner_clearance: float = 0.08
    """Least distance (m) from a doorway's side to the face of a wall meeting its wall."""
    door_width: tuple[float, float] = (0.6, 0.85)
    """Clear width of the doors of carved rooms (m)."""
    closet_probability: float = 0.8
    """Chance of a closet off each bedroom."""
    walk_in_probability: float = 0.4
    """Chance that a bedroom's closet is a walk-in wardrobe."""
    closet_size: tuple[tuple[float, float], tuple[float, float]] = ((0.6, 0.8), (1.0, 1.9))
    """Reach-in closet (depth, width)."""
    walk_in_size: tuple[tuple[float, float], tuple[float, float]] = ((1.1, 1.5), (1.2, 1.8))
    """Walk-in wardrobe (depth, width)."""
    ensuite_probability: float = 0.8
    """Chance of an en-suite bathroom off one bedroom, also opening onto the room beside it."""
    ensuite_size: tuple[tuple[float, float], tuple[float, float]] = ((1.5, 2.0), (1.6, 2.2))
    """En-suite bathroom (depth, width)."""
    pantry_probability: float = 0.7
    """Chance of a pantry off the kitchen."""
    pantry_size: tuple[tuple[float, float], tuple[float, float]] = ((0.8, 1.2), (0.9, 1.4))
    """Pantry (depth, width)."""
    wc_probability: float = 0.8
    """Chance of a WC carved from a room beside the hallway, its door beside that room's."""
    wc_size: tuple[tuple[float, float], tuple[float, float]] = ((1.1, 1.5), (0.9, 1.2))
    """WC (depth into the room, width along the hallway)."""
    side_gap: tuple[float, float] = (0.04, 0.12)
    """Wall (m) between two doors side by side, besides the wall they share."""
    linen_probability: float = 0.5
    """Chance of a linen closet that narrows the hallway at one end."""
    linen_size: tuple[tuple[float, float], tuple[float, float]] = ((0.5, 0.6), (0.9, 1.4))
    """Linen closet (depth, taken off the hallway's width; width along the hallway)."""
    min_left: tuple[float, float] = (1.6, 1.0)
    """Least room (m) a carve leaves its room: behind it (depth direction), beside it."""
    min_hallway_left: float = 0.8
    """Least hallway width (m, on centrelines) a linen closet leaves."""

    def __post_init__(self) -> None:
        errors = []
        for f in fields(self):
            value = getattr(self, f.name)
            if f.name.endswith("probability") and not 0 <= value <= 1:
                errors.append(f"{f.name} must be a probability in [0, 1], got {value}")
            ranges = value if f.name.endswith("_size") else (value,) if f.name.endswith(("_width", "_reach", "_gap")) else ()
            for low, high in ranges:
                if not 0 < low <= high:
                    errors.append(f"{f.name} must hold ranges with 0 < low <= high, got {value}")
        if errors:
            raise InputError("RealLayoutConfig: " + "; ".join(errors))


@dataclass(frozen=True)
class ProceduralConfig:
    """How houses are generated. Ranges are ``(low, high)``, drawn uniformly per house."""

    rooms: tuple[int, int] = (3, 12)
    """Rooms per storey (inclusive range); URI option ``rooms=8`` or ``rooms=4-8``."""
    floors: int = 1
    """Storeys stacked on the same footprint; URI option ``floors``."""
    wall_thickness: tuple[float, float] = (0.1, 0.2)
    """Wall thickness (m)."""
    wall_height: tuple[float, float] = (2.4, 3.0)
    """Wall height from the storey's floor (m)."""
    door_width: tuple[float, float] = (0.8, 1.2)
    """Clear width of interior doorways (m)."""
    door_height: tuple[float, float] = (2.0, 2.1)
    """Height of interior doorways (m)."""
    open_plan_probability: float = 0.35
    """Chance that a doorway between two public rooms is a wide opening; URI option ``open_plan``."""
    open_plan_min_width: float = 1.8
    """Narrowest open-plan opening (m); openings take the whole shared wall less corner clearance."""
    opening_header: float = 0.3
    """Wall kept above an open-plan opening (m)."""
    extra_door_probability: float = 0.2
    """Chance of a door on each shared wall off the spanning tree (not for leaf rooms)."""
    corner_clearance: float = 0.3
    """Least distance (m) from a doorway's side to the face of a wall meeting its wall."""
    doorway_clearance: float = 0.9
    """Depth (m) in front of and behind every doorway kept free of furniture."""
    doorway_side_margin: float = 0.1
    """Extra width (m) on both sides of a doorway's furniture-free zone."""
    room_area: tuple[float, float] = (10.0, 16.0)
    """Mean footprint area per room (m²) used to size the house."""
    footprint_aspect: tuple[float, float] = (1.0, 1.7)
    """Long over short side of the footprint's bounding box."""
    l_footprint_probability: float = 0.35
    """Chance that the footprint is an L rather than a rectangle."""
    l_footprint_cut: tuple[float, float] = (0.3, 0.5)
    """Fraction of each side taken by the notch of an L footprint."""
    l_rooms_max: int = 2
    """Most L-shaped rooms (two merged cells) per storey."""
    l_room_probability: float = 0.6
    """Chance of each of the ``l_rooms_max`` L-shaped rooms."""
    l_room_max_area: float = 32.0
    """Largest L-shaped room (m²)."""
    min_room_side: float = 1.6
    """Shortest side of a split cell (m)."""
    split_fraction: tuple[float, float] = (0.35, 0.65)
    """Where along its long side a cell is split."""
    hallway_probability: float = 0.6
    """Chance of carving a hallway strip across the footprint first."""
    hallway_width: tuple[float, float] = (1.2, 1.5)
    """Hallway width on centrelines (m)."""
    hallway_min_rooms: int = 5
    """Fewest rooms per storey for a hallway strip."""
    hallway_aspect: float = 2.5
    """Narrow rooms at least this elongated (and no wider than hallway_width's high end) are hallways."""
    grid: float = 0.05
    """Snap (m) for split positions, so shared edges match exactly."""
    slab_thickness: float = 0.15
    """Floor slab thickness (m)."""
    ceilings: bool = True
    """Build ceilings; URI option ``ceilings``."""
    furniture: bool = True
    """Furnish rooms; URI option ``furniture``."""
    furnishing: FurnitureConfig = field(default_factory=FurnitureConfig)
    """Furniture placement rules."""
    texture_size: int = 64
    """Side of the square procedural textures (px)."""
    texture_tile: float = 1.0
    """World size (m) of one texture repeat."""
    ambient: float = 0.35
    """Baked brightness of a face turned fully away from the light."""
    light_direction: tuple[float, float, float] = (0.5, 0.8, 0.3)
    """Direction towards the baked light (distinct components give each axis its own shade)."""
    probe_offset: float = 0.01
    """Step (m) off a structure face along its normal to find the room it faces."""
    layout_attempts: int = 40
    """Layouts tried per storey before giving up."""
    layout: str = "classic"
    """Floor-plan style, one of :data:`LAYOUTS`; URI option ``layout``."""
    real: RealLayoutConfig = field(default_factory=RealLayoutConfig)
    """What ``layout="real"`` adds."""

    def __post_init__(self) -> None:
        errors = []
        lo, hi = self.rooms
        if not 1 <= lo <= hi <= MAX_ROOMS:
            errors.append(f"rooms must satisfy 1 <= low <= high <= {MAX_ROOMS}, got {self.rooms}")
        if not 1 <= self.floors <= MAX_FLOORS:
            errors.append(f"floors must be in 1..{MAX_FLOORS}, got {self.floors}")
        for name in ("wall_thickness", "wall_height", "door_width", "door_height", "room_area", "footprint_aspect",
                     "l_footprint_cut", "split_fraction", "hallway_width"):  # fmt: skip
            low, high = getattr(self, name)
            if not 0 < low <= high:
                errors.append(f"{name} must satisfy 0 < low <= high, got {(low, high)}")
        for name in ("open_plan_probability", "extra_door_probability", "l_footprint_probability",
                     "l_room_probability", "hallway_probability"):  # fmt: skip
            if not 0 <= getattr(self, name) <= 1:
                errors.append(f"{name} must be a probability in [0, 1], got {getattr(self, name)}")
        if self.layout not in LAYOUTS:
            errors.append(f"layout must be one of {', '.join(LAYOUTS)}, got {self.layout!r}")
        if self.door_height[1] >= self.wall_height[0] or self.opening_header >= self.wall_height[0]:
            errors.append(f"door_height {self.door_height} must stay below wall_height {self.wall_height}")
        if errors:
            raise InputError("ProceduralConfig: " + "; ".join(errors))

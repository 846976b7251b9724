"""Top-down pictures of navigable maps, regions, entrances, doors and paths (matplotlib)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .navmap import NavMap


def _axes_extent(navmap: NavMap) -> list[float]:
    h, w = navmap.shape
    return [navmap.x0, navmap.x0 + w * navmap.resolution, navmap.z0 + h * navmap.resolution, navmap.z0]


LEGEND = {
    "navigable": "navigable (colour: island)",
    "region": "region box / floor polygon",
    "inferred": "inferred room (score)",
    "entrance": "entrance (arrow points in)",
    "door": "door",
    "path": "shortest path",
    "start": "start",
    "goal": "goal",
}
"""Legend labels of what :func:`draw_level` draws."""


def draw_level(ax, navmap: NavMap, regions=(), entrances=(), doors=(), paths=(), title: str = "",
               legend: bool = True) -> None:
    """Draw one level on matplotlib axes: x to the right, z downwards (as the grid).

    Every kind of mark drawn carries a :data:`LEGEND` label (once); ``legend`` draws
    the legend beside the axes (a caller adding its own labelled lines can call
    ``ax.legend()`` itself instead).
    """
    import matplotlib.pyplot as plt

    islands = navmap.islands.astype(float)
    islands[islands < 0] = np.nan
    background = np.where(navmap.navigable, np.nan, 0.0)
    extent = _axes_extent(navmap)
    ax.imshow(background, extent=extent, cmap="Greys", vmin=-1.0, vmax=1.5, interpolation="nearest")
    cmap = plt.get_cmap("tab20")
    rgba = cmap(np.mod(np.nan_to_num(islands, nan=0), 20).astype(int) / 19.0)
    rgba[..., 3] = np.where(np.isnan(islands), 0.0, 0.55)
    ax.imshow(rgba, extent=extent, interpolation="nearest")
    ax.fill([], [], color=cmap(0.0), alpha=0.55, label=LEGEND["navigable"])  # images have no legend entry
    labelled: set[str] = set()

    def once(key: str) -> str | None:
        """The legend label of ``key`` the first time it is drawn."""
        if key in labelled:
            return None
        labelled.add(key)
        return LEGEND[key]

    for region in regions:
        # Inferred rooms (a2data.rooms) in purple, without their box (it says nothing new).
        colour = "tab:purple" if region.inferred else "tab:blue"
        kind = "inferred" if region.inferred else "region"
        lo, hi = region.aabb_min, region.aabb_max
        label = once(kind)
        if not region.inferred or region.floor_polygon is None:
            ax.add_patch(plt.Rectangle((lo[0], lo[2]), hi[0] - lo[0], hi[2] - lo[2], fill=False, ec=colour, lw=0.8, ls="--",
                                       label=label))
            label = None
        if region.floor_polygon is not None:
            poly = np.vstack([region.floor_polygon, region.floor_polygon[:1]])
            ax.plot(poly[:, 0], poly[:, 1], color=colour, lw=1.2, label=label)
        centre = region.floor_polygon.mean(axis=0) if region.floor_polygon is not None else (lo[[0, 2]] + hi[[0, 2]]) / 2
        text = f"{region.id}:{region.label}" + (f" {region.score:.2f}" if region.score is not None else "")
        ax.text(centre[0], centre[1], text, fontsize=6, ha="center", va="center", color="indigo" if region.inferred else "navy")
    for door in doors:
        ax.plot(door.center[0], door.center[2], marker="s", ms=5, mfc="none", mec="black", mew=1.2, ls="none",
                label=once("door"))
    if len(entrances):  # arrows (annotations) have no legend entry
        ax.plot([], [], marker=r"$\rightarrow$", ms=9, color="red", ls="none", label=LEGEND["entrance"])
    for entrance in entrances:
        x, z = entrance.center[0], entrance.center[2]
        dx, dz = entrance.normal_xz * 0.4
        ax.annotate("", xy=(x + dx, z + dz), xytext=(x, z), arrowprops=dict(arrowstyle="->", color="red", lw=1.3))
    for path in paths:
        points = np.asarray(path)
        ax.plot(points[:, 0], points[:, -1], color="darkorange", lw=0.9, alpha=0.8, label=once("path"))
        ax.plot(points[0, 0], points[0, -1], "o", color="green", ms=3, label=once("start"))
        ax.plot(points[-1, 0], points[-1, -1], "x", color="crimson", ms=4, label=once("goal"))
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("x (m)")
    ax.set_ylabel("z (m)")
    ax.set_aspect("equal")
    if legend:
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.01, 1.0), borderaxespad=0.0)


def save_topdown(path: str | Path, navmaps, regions=(), entrances=(), doors=(), paths_by_level=None, title: str = "") -> Path:
    """One panel per level, written as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    n = len(navmaps)
    fig, axes = plt.subplots(1, n, figsize=(8.5 * n, 6), squeeze=False)  # 1.5 in of each panel: the legend
    for ax, navmap in zip(axes[0], navmaps):
        level = navmap.level
        floor_doors = [d for d in doors if abs(d.center[1] - navmap.floor_y) < 1.0]
        draw_level(
            ax,
            navmap,
            [r for r in regions if r.level == level],
            [e for e in entrances if e.level == level],
            floor_doors,
            (paths_by_level or {}).get(level, ()),
            f"{title} level {level} (floor y = {navmap.floor_y:.2f} m)",
        )
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=130)
    plt.close(fig)
    return path

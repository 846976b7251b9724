"""Figures of a dataset: distance histograms, episodes per scene, rejections, goal images, paths.

:func:`dataset_figures` computes the numbers (pure, from the Arrow columns and
the shard index); :func:`write_report` draws the PNGs with matplotlib (Agg) and
writes ``README.md`` linking them. Files written into the output folder:

=============================  =====================================================
``geodesic_distance.png``      histogram of geodesic distance (m), one panel per action
``geodesic_ratio.png``         histogram of geodesic / euclidean distance per action
``episodes_per_scene.png``     bars: episodes per scene, one colour per action (not drawn
                               when every scene has the same count: README.md says so)
``rejections.png``             bars: rejected samples per reason, per action
``goal_images.png``            grid of goal images, one row per action
``topdown_<scene>.png``        top-down map (a2data.topdown) with a sample of paths, for
                               every scene up to ``max_topdown_scenes`` (natural order)
``README.md``                  summary table and links to the above
=============================  =====================================================
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping

import re

import numpy as np

from .errors import DatasetError, InputError
from .names import check_path_name
from .outputs import Staging
from .reader import Dataset

HIST_MIN_SPAN = 1e-6
"""Relative spread below which a histogram's values count as one value (drawn over ±0.5)."""
FIGURES = ("geodesic_distance", "geodesic_ratio", "episodes_per_scene", "rejections", "goal_images")
"""Figures every report may write (and ``topdown_<scene>``): the PNGs of an earlier report it replaces."""
README_NAME = "README.md"
README_TITLE = "# Dataset statistics: "
"""How every report's README.md starts: the mark of a folder a2data stats may write again."""


@dataclass(frozen=True)
class StatsConfig:
    """What ``a2data stats`` draws."""

    bins: int = 30
    """Histogram bins."""
    goal_images_per_action: int = 8
    """Goal images per row of the grid."""
    paths_per_scene: int = 20
    """Paths drawn on each scene's top-down map (spread over the actions)."""
    max_topdown_scenes: int = 50
    """Top-down maps drawn at most: every scene up to this many, else the first ones in
    natural order (``procedural-3`` before ``procedural-10``); ``--scene`` picks others."""
    seed: int = 0
    """Seed of the samples of goal images and paths."""
    dpi: int = 110
    """Resolution of the PNGs."""
    progress: bool = True
    """Show a progress bar over the top-down maps (each loads its scene)."""
    well_posedness: bool = True
    """Add the well-posedness figures per action (:mod:`a2data.wellposed`; loads every scene's maps)."""


@dataclass(frozen=True)
class DatasetFigures:
    """The numbers behind the plots.

    geodesic, ratio : action → (n,) float64 per episode (ratio = geodesic / euclidean).
    episodes : (scene, action) → episode count.
    rejections : action → {reason: count}.
    """

    total: int
    actions: tuple[str, ...]
    scene_ids: tuple[str, ...]
    geodesic: Mapping[str, np.ndarray]
    ratio: Mapping[str, np.ndarray]
    episodes: Mapping[tuple[str, str], int]
    rejections: Mapping[str, Mapping[str, int]]
    expert_steps: Mapping[str, np.ndarray] = field(default_factory=dict)
    """action → (n,) number of expert actions per episode."""


def plural(count: int, noun: str) -> str:
    """``1 action``, ``2 actions``.

    >>> plural(1, "action"), plural(0, "scene")
    ('1 action', '0 scenes')
    """
    return f"{count} {noun}" if count == 1 else f"{count} {noun}s"


def natural_key(scene_id: str) -> tuple:
    """Sort key that orders the numbers inside ids by value: ``procedural-3`` < ``procedural-10``."""
    return tuple(int(part) if part.isdigit() else part for part in re.split(r"(\d+)", scene_id))


def topdown_scenes(scene_ids, limit: int) -> list[str]:
    """The scenes ``a2data stats`` draws maps of: the first ``limit`` in natural order."""
    return sorted(scene_ids, key=natural_key)[:limit]


def uniform_counts(figures: "DatasetFigures") -> dict[str, int] | None:
    """action → the episode count every scene has, when each action's count is the same
    in every scene of the selection; None when some differ (then bars say more)."""
    counts = {}
    for action in figures.actions:
        values = {figures.episodes.get((scene, action), 0) for scene in figures.scene_ids}
        if len(values) != 1:
            return None
        counts[action] = values.pop()
    return counts


def dataset_figures(dataset: Dataset) -> DatasetFigures:
    """Per-action distance arrays, per-scene counts and rejection totals of a selection."""
    table = dataset.table(["action", "scene_id", "geodesic_distance", "euclidean_distance", "expert_actions"])
    actions = np.asarray(table.column("action").to_pylist(), dtype=object)
    geodesic = table.column("geodesic_distance").to_numpy()
    euclidean = table.column("euclidean_distance").to_numpy()
    steps = np.array([len(a) for a in table.column("expert_actions").to_pylist()], dtype=np.int64)
    ratio = geodesic / np.maximum(euclidean, 1e-9)
    names = dataset.actions
    rejections: dict[str, Counter] = {a: Counter() for a in names}
    for entry in dataset.entries:
        rejections[entry.action].update(entry.rejections)
    episodes = Counter()
    for entry in dataset.entries:
        episodes[(entry.scene_id, entry.action)] += entry.rows
    return DatasetFigures(
        total=len(dataset),
        actions=names,
        scene_ids=dataset.scene_ids,
        geodesic={a: geodesic[actions == a] for a in names},
        ratio={a: ratio[actions == a] for a in names},
        episodes=dict(episodes),
        rejections={a: dict(c.most_common()) for a, c in rejections.items()},
        expert_steps={a: steps[actions == a] for a in names},
    )


# --------------------------------------------------------------------------------------
# Drawing
# --------------------------------------------------------------------------------------


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: Path, dpi: int) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    _pyplot().close(fig)
    return path


def _histograms(values: Mapping[str, np.ndarray], xlabel: str, title: str, path: Path, config: StatsConfig) -> Path:
    plt = _pyplot()
    actions = list(values)
    fig, axes = plt.subplots(1, max(len(actions), 1), figsize=(3.2 * max(len(actions), 1), 2.8), squeeze=False)
    for ax, action in zip(axes[0], actions):
        data = np.asarray(values[action], dtype=np.float64)
        data = data[np.isfinite(data)]  # a damaged row's NaN is reported elsewhere, not drawn
        ax.hist(data, bins=config.bins, range=_hist_range(data), color="tab:blue", alpha=0.85)
        if len(data):
            ax.axvline(float(np.median(data)), color="tab:red", lw=1, ls="--", label=f"median {np.median(data):.2f}")
            ax.legend(fontsize=7)
        ax.set_title(f"{action} (n={len(data)})", fontsize=9)
        ax.set_xlabel(xlabel, fontsize=8)
    axes[0][0].set_ylabel("episodes", fontsize=8)
    fig.suptitle(title, fontsize=10)
    return _save(fig, path, config.dpi)


def _hist_range(data: np.ndarray) -> tuple[float, float] | None:
    """The histogram's x range: the data's, widened around a (nearly) single value, where
    numpy cannot make ``bins`` bins (all paths straight: tortuosity 1.0 and 0.9999999999999998).

    >>> _hist_range(np.array([1.0, 0.9999999999999998]))
    (0.5, 1.5)
    """
    if not len(data):
        return None
    lo, hi = float(data.min()), float(data.max())
    if hi - lo <= HIST_MIN_SPAN * max(1.0, abs(hi)):
        middle = round((lo + hi) / 2, 6)
        return middle - 0.5, middle + 0.5
    return lo, hi


def _grouped_bars(groups: list[str], series: Mapping[str, list[float]], ylabel: str, title: str, path: Path,
                  config: StatsConfig) -> Path:
    """Bars of ``series`` (name → one value per group) side by side per group."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(max(4.0, 0.9 * len(groups) * max(len(series), 1) * 0.4 + 2.5), 3.2))
    width = 0.8 / max(len(series), 1)
    x = np.arange(len(groups))
    for i, (name, heights) in enumerate(series.items()):
        ax.bar(x + (i - (len(series) - 1) / 2) * width, heights, width, label=name)
    ax.set_xticks(x, groups, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(ylabel, fontsize=8)
    ax.set_title(title, fontsize=10)
    if series:
        ax.legend(fontsize=7)
    if not groups:
        ax.text(0.5, 0.5, "none", transform=ax.transAxes, ha="center", va="center")
    return _save(fig, path, config.dpi)


def _goal_image_grid(dataset: Dataset, path: Path, config: StatsConfig) -> Path:
    plt = _pyplot()
    rng = np.random.default_rng(config.seed)
    actions = dataset.actions
    n = config.goal_images_per_action
    fig, axes = plt.subplots(max(len(actions), 1), n, figsize=(1.4 * n, 1.55 * max(len(actions), 1)), squeeze=False)
    for ax in axes.ravel():
        ax.axis("off")
    for row, action in enumerate(actions):
        keys = list(dataset.filter(action=action).keys())
        chosen = sorted(rng.choice(len(keys), size=min(n, len(keys)), replace=False)) if keys else []
        for col, k in enumerate(chosen):
            episode = dataset.episode(*keys[k])
            ax = axes[row][col]
            ax.imshow(episode.goal_image_rgb)
            ax.set_title(f"{episode.scene_id}#{episode.episode_id}", fontsize=5)
        axes[row][0].text(-0.1, 0.5, action, transform=axes[row][0].transAxes, rotation=90, ha="right", va="center",
                          fontsize=9)
    fig.suptitle("goal images (random sample per action)", fontsize=10)
    return _save(fig, path, config.dpi)


def _topdown(dataset: Dataset, scene_id: str, path: Path, config: StatsConfig) -> Path:
    from .topdown import save_topdown

    maps = dataset.scene_maps(scene_id)
    rng = np.random.default_rng(config.seed)
    subset = dataset.filter(scene=scene_id)
    keys = list(subset.keys())
    chosen = sorted(rng.choice(len(keys), size=min(config.paths_per_scene, len(keys)), replace=False)) if keys else []
    paths_by_level: dict[int, list[np.ndarray]] = {}
    for k in chosen:
        record = subset.record(*keys[k])
        paths_by_level.setdefault(record.level, []).append(record.path)
    scene = maps.scene
    return save_topdown(path, maps.navmaps, scene.regions, maps.entrances, scene.doors, paths_by_level,
                        title=f"{scene_id}: {len(chosen)} of {len(keys)} paths")


def write_report(dataset: Dataset, out: Path | str, config: StatsConfig = StatsConfig(),
                 problems: list[str] | None = None) -> dict[str, Path]:
    """Write the PNGs and ``README.md`` into ``out``; returns name → path of every file written.

    With ``problems`` (a list), a scene whose map cannot be rebuilt is left out of the
    top-down figures and its error appended there, instead of stopping the report."""
    out = Path(out)
    earlier = earlier_report(out)
    with Staging(out, dataset.root) as staging:
        written = _draw(dataset, staging.path(""), config, problems)
        finals = {name: staging.add(path) for name, path in written.items()}
        ours = [p for p in out.glob("*.png") if p.is_file() and _figure_name(p.stem)] + [out / README_NAME] if earlier else []
        staging.commit(replaceable=ours, stale=ours)  # a figure of an earlier report not drawn now would contradict README.md
    return finals


def _figure_name(stem: str) -> bool:
    return stem in FIGURES or stem.startswith("topdown_")


def earlier_report(out: Path | str) -> bool:
    """Whether ``out`` holds a report of this command (its ``README.md`` starts with our title);
    :class:`InputError` when it holds a ``README.md`` of someone else's, which a report must not replace."""
    readme = Path(out) / README_NAME
    if not readme.is_file() or readme.is_symlink():
        if readme.exists() or readme.is_symlink():
            raise InputError(f"--out {out}: {readme} is not a file a2data stats wrote; choose another --out")
        return False
    with open(readme, "rb") as f:
        head = f.read(len(README_TITLE.encode()))
    if head != README_TITLE.encode():
        raise InputError(f"--out {out}: {readme} is not an a2data stats report (it does not start with "
                         f"{README_TITLE!r}); a2data stats does not replace it: choose another --out")
    return True


def _draw(dataset: Dataset, out: Path, config: StatsConfig, problems: list[str] | None) -> dict[str, Path]:
    out.mkdir(parents=True, exist_ok=True)
    figures = dataset_figures(dataset)
    written = {
        "geodesic_distance": _histograms(figures.geodesic, "geodesic distance (m)", "geodesic distance per action",
                                         out / "geodesic_distance.png", config),
        "geodesic_ratio": _histograms(figures.ratio, "geodesic / euclidean", "path tortuosity per action",
                                      out / "geodesic_ratio.png", config),
    }
    if uniform_counts(figures) is None:
        written["episodes_per_scene"] = _grouped_bars(
            list(figures.scene_ids),
            {a: [figures.episodes.get((s, a), 0) for s in figures.scene_ids] for a in figures.actions},
            "episodes", "episodes per scene", out / "episodes_per_scene.png", config,
        )
    reasons = sorted({r for counts in figures.rejections.values() for r in counts})
    written["rejections"] = _grouped_bars(
        reasons, {a: [figures.rejections[a].get(r, 0) for r in reasons] for a in figures.actions},
        "rejected samples", "rejection reasons (from meta/shards.parquet)", out / "rejections.png", config,
    )
    written["goal_images"] = _goal_image_grid(dataset, out / "goal_images.png", config)
    scenes = topdown_scenes(figures.scene_ids, config.max_topdown_scenes)
    if config.progress:
        from tqdm import tqdm

        scenes = tqdm(scenes, unit="map", desc="top-down maps", leave=False)
    for scene_id in scenes:
        name = f"topdown_{check_path_name(scene_id, 'scene id')}"
        try:
            written[name] = _topdown(dataset, scene_id, out / f"{name}.png", config)
        except DatasetError as error:
            if problems is None:
                raise
            problems.append(str(error))
    readme = out / README_NAME
    text = _markdown(dataset, figures, written)
    if config.well_posedness:
        from . import wellposed

        text += "\n" + wellposed.markdown(wellposed.well_posedness(dataset, progress=config.progress, problems=problems))
    readme.write_text(text, encoding="utf-8")
    written["README"] = readme
    return written


def _markdown(dataset: Dataset, figures: DatasetFigures, written: Mapping[str, Path]) -> str:
    lines = [
        f"{README_TITLE}`{dataset.root}`",
        "",
        f"{plural(figures.total, 'episode')}, {plural(len(figures.actions), 'action')}, "
        f"{plural(len(figures.scene_ids), 'scene')} (splits: {', '.join(dataset.splits) or 'none recorded'}).",
        "",
    ]
    uniform = uniform_counts(figures)
    if uniform is not None:
        each = ", ".join(f"{plural(n, 'episode')} of {a}" for a, n in uniform.items())
        lines += [f"Every scene has {each} (so no episodes-per-scene figure).", ""]
    drawn = sum(name.startswith("topdown_") for name in written)
    if drawn < len(figures.scene_ids):
        lines += [f"Top-down maps of the first {drawn} of {len(figures.scene_ids)} scenes in natural order "
                  f"(`a2data stats --scene S ...` draws others).", ""]
    lines += [
        "| action | episodes | scenes | geodesic median (m) | geodesic range (m) | ratio median | expert steps median | rejected |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for a in figures.actions:
        g, r, s = figures.geodesic[a], figures.ratio[a], figures.expert_steps[a]
        scenes = sum(1 for (scene, action), n in figures.episodes.items() if action == a and n)
        rng_text = f"{g.min():.2f}–{g.max():.2f}" if len(g) else "–"
        median = (lambda v, f: f.format(float(np.median(v))) if len(v) else "–")
        lines.append(f"| {a} | {len(g)} | {scenes} | {median(g, '{:.2f}')} | {rng_text} | {median(r, '{:.2f}')} | "
                     f"{median(s, '{:.0f}')} | {sum(figures.rejections[a].values())} |")
    lines += ["", "## Figures", ""]
    titles = {
        "geodesic_distance": "Geodesic distance per action",
        "geodesic_ratio": "Geodesic / euclidean distance per action",
        "episodes_per_scene": "Episodes per scene",
        "rejections": "Rejection reasons",
        "goal_images": "Goal images",
    }
    for name, path in written.items():
        title = titles.get(name, f"Top-down map and paths: {name.removeprefix('topdown_')}")
        lines += [f"### {title}", "", f"![{title}]({path.name})", ""]
    return "\n".join(lines)

"""Export a dataset to habitat-lab's PointNav-v1 episode layout (and ZSON's goal cache).

Layout written under ``out`` (``split`` defaults to the stem of the manifest the
exported actions were built from, as recorded in ``meta/info.json``, else ``train``)::

    <out>/<split>/<split>.json.gz                    {"episodes": []}
    <out>/<split>/content/<scene>.json.gz            {"episodes": [...]}  every exported action of <scene>
    <out>/<split>/goal_cache/<action>/<scene>.npy    float16 (N, 1, D) ZSON image-goal cache (when embeddings exist)
    <out>/scenes/<scene>.glb (+ .regions.json)       meshes exported for scenes habitat cannot load from source

One export holds every action of the dataset, or those named (``actions``); a content
file holds all exported episodes of its scene, ordered by (action, episode id).

Episodes are what habitat-lab's ``PointNavDatasetV1.from_json`` accepts: it builds each
with ``NavigationEpisode(**episode)`` and each goal with ``NavigationGoal(**goal)``,
keyword-only attrs classes, so only their field names appear at the top level
(:data:`EPISODE_KEYS`, :data:`GOAL_KEYS`):

- ``episode_id``: ``"<action>-<id>"`` (unique within a content file), or ``"<id>"``
  with ``numeric_ids`` (one action only: ZSON reads ``int(episode_id)`` to index its cache);
- ``scene_id``: the mesh file habitat loads, absolute, or relative to ``scenes_dir``
  (habitat joins relative ids with its ``scenes_dir``). With ``scene_files="source"``
  mesh and HM3D scenes name their own ``.glb`` and Matterport scenes the mesh beside
  the ``.house``; generated scenes (procedural, ProcTHOR) are written with
  :func:`a2data.scenes.mesh.export_scene` to ``<out>/scenes/``. Matterport and HM3D
  meshes are Z-up in the file: habitat must load them with +Z up (its mp3d / hm3d scene
  dataset configs do, see ``scene_dataset_config``); ``scene_files="export"`` writes every
  scene as a Y-up GLB in the episodes' own frame instead;
- ``start_position`` (x, y, z) and ``start_rotation`` ``[x, y, z, w]``;
- ``goals``: ``[{"position": goal_position, "radius": goal_radius}]``;
- ``info``: everything else (:data:`INFO_KEYS`): distances, action, level, region,
  entrances, the explicit goal rotation and goal-image pose (habitat's own ImageNav goal
  yaw comes from ``hash()`` and is not reproducible), the expert's actions and the path.

``shortest_paths`` is left out. Output is deterministic: JSON with sorted keys and gzip
with ``mtime=0``, so the same dataset gives the same bytes.

ZSON goal cache: when ``a2data embed`` has written CLIP embeddings of the goal images
(read with :func:`a2data.embed.load_embeddings`, (N, D) by episode id), their :func:`goal_cache`
(float16, (N, 1, D): one view per goal) is written per (scene, action) under the
``goal_cache/<action>/`` folder of the split, named ``<scene>.npy`` as ZSON expects; point
ZSON's cache folder at it and export that action with ``numeric_ids``.
"""

from __future__ import annotations

import gzip
import io
import json
import os
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable, Iterable

import numpy as np

from .atomic import atomic_write
from .embed import embedding_models, load_embeddings, model_dir_name
from .errors import DatasetError, InputError, OutputError
from .metadata import VERIFY_HINT, DatasetInfo, read_meta
from .names import check_path_name, path_name_problem
from .outputs import Staging
from .scenes.uri import SceneURI, parse_uri
from .shards import (
    DatasetLayout,
    EpisodeRecord,
    read_shard_records,
    verify_shard_against,
)

EPISODE_KEYS = (
    "episode_id", "scene_id", "scene_dataset_config", "additional_obj_config_paths", "start_position",
    "start_rotation", "info", "goals", "start_room", "shortest_paths",
)  # fmt: skip
"""Fields of habitat-lab's ``NavigationEpisode``: the only keys an exported episode may have."""
GOAL_KEYS = ("position", "radius")
"""Fields of habitat-lab's ``NavigationGoal``."""
INFO_KEYS = (
    "action", "episode_index", "scene", "level", "region_id", "region_label", "entrance_ids",
    "geodesic_distance", "euclidean_distance", "goal_rotation", "goal_image_position", "goal_image_rotation",
    "expert_actions", "path", "seed",
)  # fmt: skip
"""Keys of an exported episode's ``info``."""

SCENE_FILE_MODES = ("source", "export")
DEFAULT_SPLIT = "train"
"""Split name when the dataset records no manifest."""
CONTENT_DIR = "content"
GOAL_CACHE_DIR = "goal_cache"
SCENES_DIR = "scenes"
JSON_GZ = ".json.gz"
HABITAT_MESH_SUFFIXES = (".glb", ".gltf", ".ply", ".obj")
"""Mesh files habitat-sim loads as scenes."""
GZIP_LEVEL = 6
"""gzip compression level of the episode files."""
GOAL_CACHE_DTYPE = np.float16
"""ZSON stores its image-goal cache as float16."""


@dataclass(frozen=True)
class HabitatExportConfig:
    """What ``a2data export habitat`` writes; the CLI parses into this."""

    dataset: Path
    """The a2data dataset (the ``--out`` of ``a2data build``)."""
    out: Path
    """Folder the habitat dataset is written to."""
    split: str | None = None
    """Split name; None: the stem of the exported actions' manifest (``train`` if none is recorded)."""
    actions: tuple[str, ...] = ()
    """Actions to export; empty: every action in the dataset."""
    data_root: Path | None = None
    """Folder relative scene URIs resolve against (as given to ``a2data build``); None: the manifest's folder."""
    scenes_dir: Path | None = None
    """Write ``scene_id`` relative to this folder (habitat's ``scenes_dir``); None: absolute paths."""
    scene_files: str = "source"
    """``source``: reference loadable source meshes, export only generated scenes; ``export``: export every scene."""
    scene_dataset_config: str | None = None
    """Written as every episode's ``scene_dataset_config`` when given (e.g. habitat's hm3d config)."""
    numeric_ids: bool = False
    """``episode_id`` = ``"<id>"`` instead of ``"<action>-<id>"`` (needs a single exported action)."""
    clip_model: str | None = None
    """CLIP model whose ``a2data embed`` embeddings become ZSON goal caches; None: the one
    model embedded, if any (no caches when the dataset has no embeddings)."""
    overwrite: bool = False
    """Replace ``<out>/<split>`` if it exists (otherwise an existing, non-empty split is an error)."""

    def __post_init__(self) -> None:
        check_output_options(self.scene_files, self.split)


def check_output_options(scene_files: str, split: str | None) -> None:
    """The ``--scene-files`` and ``--split`` of an export, or an :class:`InputError`."""
    if scene_files not in SCENE_FILE_MODES:
        raise InputError(f"--scene-files must be one of {', '.join(SCENE_FILE_MODES)}, got {scene_files!r}")
    if split is not None and (path_name_problem(split) or split.startswith(".")):
        raise InputError(f"--split must be a folder name, got {split!r}")


@dataclass(frozen=True)
class HabitatExport:
    """What an export wrote."""

    split: str
    split_dir: Path
    content_files: tuple[Path, ...]
    """One ``content/<scene>.json.gz`` per scene."""
    goal_caches: tuple[Path, ...]
    """``goal_cache/<action>/<scene>.npy`` files written."""
    scene_files: dict = field(default_factory=dict)
    """scene id → the mesh path episodes name (as written)."""
    episodes: dict = field(default_factory=dict)
    """action → episodes exported."""
    left_out: tuple[str, ...] = ()
    """``"<scene> <action>: <status> (<error>)"`` for scenes not exported (failed, skipped)."""


# --- Episodes ----------------------------------------------------------------------------


def _floats(values: np.ndarray) -> list:
    return np.asarray(values, dtype=np.float64).tolist()


def episode_id_text(action: str, episode_id: int, numeric: bool = False) -> str:
    """The habitat ``episode_id`` of an episode: ``"goTo-3"`` (or ``"3"`` when ``numeric``)."""
    return str(int(episode_id)) if numeric else f"{action}-{int(episode_id)}"


def habitat_episode(
    record: EpisodeRecord, scene_path: str, numeric_id: bool = False, scene_dataset_config: str | None = None
) -> dict:
    """One habitat PointNav-v1 episode (a dict of :data:`EPISODE_KEYS`) from a shard record."""
    episode = {
        "episode_id": episode_id_text(record.action, record.episode_id, numeric_id),
        "scene_id": scene_path,
        "start_position": _floats(record.start_position),
        "start_rotation": _floats(record.start_rotation),
        "goals": [{"position": _floats(record.goal_position), "radius": float(record.goal_radius)}],
        "info": {
            "action": record.action,
            "episode_index": int(record.episode_id),
            "scene": record.scene_id,
            "level": int(record.level),
            "region_id": int(record.region_id),
            "region_label": record.region_label,
            "entrance_ids": [int(i) for i in record.entrance_ids],
            "geodesic_distance": float(record.geodesic_distance),
            "euclidean_distance": float(record.euclidean_distance),
            "goal_rotation": _floats(record.goal_rotation),
            "goal_image_position": _floats(record.goal_image_position),
            "goal_image_rotation": _floats(record.goal_image_rotation),
            "expert_actions": [int(a) for a in record.expert_actions],
            "path": _floats(record.path),
            "seed": int(record.seed),
        },
    }
    if scene_dataset_config is not None:
        episode["scene_dataset_config"] = scene_dataset_config
    assert set(episode) <= set(EPISODE_KEYS) and tuple(episode["info"]) == INFO_KEYS
    return episode


def goal_cache(embeddings: np.ndarray) -> np.ndarray:
    """ZSON's image-goal cache of one scene: (N, D) embeddings → (N, 1, D) float16 (one view each).

    Row ``i`` belongs to the episode with id ``i``.

    >>> goal_cache(np.zeros((0, 4))).shape
    (0, 1, 4)
    """
    embeddings = np.asarray(embeddings)
    if embeddings.ndim != 2 or embeddings.dtype.kind != "f":
        raise ValueError(f"goal embeddings: expected a (N, D) float array, got {embeddings.dtype} shape {embeddings.shape}")
    if not np.all(np.isfinite(embeddings)):
        raise ValueError("goal embeddings: not all finite")
    return embeddings.astype(GOAL_CACHE_DTYPE)[:, None, :]


# --- Files -------------------------------------------------------------------------------


def _write_atomic(path: Path, data: bytes) -> None:
    try:
        atomic_write(path, lambda tmp: tmp.write_bytes(data))
    except OSError as error:
        raise OutputError(f"--out: cannot write {path} ({error.strerror}); files already written are intact") from None


def json_gz_bytes(document: dict) -> bytes:
    """Deterministic gzip of a JSON document: sorted keys, no file name, ``mtime=0``."""
    text = json.dumps(document, sort_keys=True, separators=(",", ":"), allow_nan=False)
    buffer = io.BytesIO()
    with gzip.GzipFile(filename="", mode="wb", fileobj=buffer, mtime=0, compresslevel=GZIP_LEVEL) as f:
        f.write(text.encode("utf-8"))
    return buffer.getvalue()


def read_json_gz(path: Path | str) -> dict:
    """A ``.json.gz`` document (what habitat-lab reads)."""
    path = Path(path)
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            return json.load(f)
    except (OSError, ValueError) as error:
        raise DatasetError(f"{path}: not a gzipped JSON file ({error})") from None


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=False)
    return buffer.getvalue()


# --- Scenes ------------------------------------------------------------------------------


def source_mesh(uri: SceneURI) -> Path | None:
    """The mesh file habitat can load for a scene as it is, or None (generated scenes)."""
    if uri.scheme == "mesh" and uri.path.suffix.lower() in HABITAT_MESH_SUFFIXES:
        return uri.path
    if uri.scheme == "hm3d":
        from .scenes.hm3d import scene_files

        return scene_files(uri.path)["render"]
    if uri.scheme == "mp3d":
        from .scenes.mp3d import find_mesh

        return find_mesh(uri.path, uri.options)
    return None


def _scene_path_text(path: Path, scenes_dir: Path | None) -> str:
    path = Path(os.path.abspath(path))
    if scenes_dir is None:
        return path.as_posix()
    base = Path(os.path.abspath(scenes_dir))
    try:
        return path.relative_to(base).as_posix()
    except ValueError:
        raise InputError(f"--scenes-dir {scenes_dir}: scene file {path} is not inside it") from None


def scene_file(uri: SceneURI, config: HabitatExportConfig, staging: Staging) -> Path:
    """The mesh episodes of this scene name; exports the scene to ``<out>/scenes`` (staged) when needed."""
    mesh = source_mesh(uri) if config.scene_files == "source" else None
    if mesh is not None:
        if not mesh.is_file():
            raise InputError(f"scene {uri.text!r}: mesh {mesh} does not exist (pass the build's --data-root)")
        return mesh
    from .scenes import load_scene
    from .scenes.mesh import export_scene

    glb, sidecar = export_scene(load_scene(uri), staging.path(SCENES_DIR))
    staging.add(sidecar)
    return staging.add(glb)


# --- Export ------------------------------------------------------------------------------


def _split_name(config: HabitatExportConfig, info: DatasetInfo, actions: Iterable[str]) -> str:
    if config.split is not None:
        return config.split
    stems = sorted({info.action(a).split for a in actions if info.action(a).split})
    if len(stems) > 1:
        raise InputError(f"the exported actions were built from different manifests ({', '.join(stems)}); pass --split")
    return check_path_name(stems[0], "split (the manifest stem in meta/info.json)") if stems else DEFAULT_SPLIT


def _manifest_folder(info: DatasetInfo, actions: Iterable[str]) -> Path | None:
    for action in actions:
        if info.action(action).data_root:
            return Path(info.action(action).data_root)
        if info.action(action).manifest:
            return Path(info.action(action).manifest).resolve().parent
    return None


def _written_by_export(split_dir: Path, split: str) -> list[Path]:
    """Files of an earlier export in ``split_dir`` (what ``--overwrite`` may delete), nothing else."""
    found = [split_dir / f"{split}{JSON_GZ}", *split_dir.glob(f"{CONTENT_DIR}/*{JSON_GZ}"),
             *split_dir.glob(f"{GOAL_CACHE_DIR}/*/*.npy")]
    return [p for p in found if p.is_file() and not p.is_symlink()]


def _scene_files(out: Path) -> list[Path]:
    """Scene meshes and sidecars an earlier export wrote to ``<out>/scenes`` (``--overwrite`` may replace them)."""
    folder = out / SCENES_DIR
    return [p for p in folder.glob("*") if p.is_file() and not p.is_symlink()] if folder.is_dir() else []


def _clear_split(split_dir: Path) -> None:
    """After an --overwrite: remove folders an export made that are now empty."""
    for folder in sorted(split_dir.glob(f"{GOAL_CACHE_DIR}/*"), reverse=True) + [split_dir / GOAL_CACHE_DIR,
                                                                                 split_dir / CONTENT_DIR]:
        if folder.is_dir() and not folder.is_symlink() and not any(folder.iterdir()):
            folder.rmdir()


def _check_split_dir(split_dir: Path, overwrite: bool) -> None:
    from .outputs import refuse_links

    if split_dir.is_symlink() or split_dir.exists() and not split_dir.is_dir():
        raise InputError(f"{split_dir} exists and is not a folder; choose another --split / --out")
    if split_dir.exists() and any(split_dir.iterdir()) and not overwrite:
        raise InputError(f"{split_dir} exists; pass --overwrite to replace it or choose another --split / --out")
    refuse_links(split_dir, "the export folder")


def export_habitat(config: HabitatExportConfig, log: Callable[[str], None] = print) -> HabitatExport:
    """Write the habitat PointNav-v1 layout of a dataset (see the module docstring)."""
    layout = DatasetLayout(Path(config.dataset))
    meta = read_meta(layout, scenes_missing_ok=False)
    info = meta.info
    available = sorted(info.actions)
    actions = tuple(config.actions) or tuple(available)
    missing = [a for a in actions if a not in available]
    if missing:
        raise InputError(f"dataset at {layout.root} has no {', '.join(missing)} episodes; it holds {', '.join(available) or 'none'}")
    if not actions:
        raise InputError(f"dataset at {layout.root} holds no episodes")
    if config.numeric_ids and len(actions) != 1:
        raise InputError(f"--numeric-ids needs exactly one --action (ids repeat across actions), got {', '.join(actions)}")
    split = _split_name(config, info, actions)
    split_dir = Path(config.out) / split
    _check_split_dir(split_dir, config.overwrite)
    base = Path(config.data_root) if config.data_root is not None else _manifest_folder(info, actions)
    models = embedding_models(layout.root)
    if config.clip_model is not None and model_dir_name(config.clip_model) not in models:
        raise InputError(f"dataset at {layout.root} has no embeddings of {config.clip_model} (it has "
                         f"{', '.join(models) or 'none'}); run `a2data embed {layout.root} --clip-model {config.clip_model}`")
    if config.clip_model is None and len(models) > 1:
        raise InputError(f"dataset at {layout.root} has embeddings of several CLIP models ({', '.join(models)}); "
                         f"choose one with --clip-model")
    clip_model = config.clip_model or (models[0] if models else None)

    scene_rows = [r for r in meta.scenes if r["action"] in actions]
    ok = {(r["scene_id"], r["action"]) for r in scene_rows if r["status"] == "ok"}
    left_out = tuple(
        f"{r['scene_id']} {r['action']}: {r['status']} ({r['error']})" for r in scene_rows if r["status"] != "ok"
    )
    uris = {}
    for row in scene_rows:
        if (row["scene_id"], row["action"]) in ok and row["scene_id"] not in uris:
            uris[row["scene_id"]] = parse_uri(row["uri"], base=base)

    shards: dict = defaultdict(list)
    for row in meta.shards:
        if (row["scene_id"], row["action"]) in ok:
            shards[row["scene_id"], row["action"]].append(row)

    with Staging(Path(config.out), layout.root, hint="pass --overwrite to replace it") as staging:
        content_files, caches, scene_paths, counts = _stage_habitat(
            config, layout, split, uris, shards, ok, actions, clip_model, staging)
        earlier = _written_by_export(split_dir, split) if config.overwrite else []
        staging.commit(replaceable=earlier + (_scene_files(Path(config.out)) if config.overwrite else []), stale=earlier)
    _clear_split(split_dir)

    log(
        f"a2data export habitat: {sum(counts.values())} episodes ({', '.join(f'{a} {n}' for a, n in sorted(counts.items()))}) "
        f"of {len(content_files)} scenes → {split_dir}" + (f", {len(caches)} goal caches" if caches else "")
    )
    for line in left_out:
        log(f"  left out {line}")
    return HabitatExport(split, split_dir, tuple(content_files), tuple(caches), scene_paths, dict(counts), left_out)


def _stage_habitat(config, layout, split, uris, shards, ok, actions, clip_model, staging: Staging):
    """Every file of a habitat export, written into ``staging``; what :class:`HabitatExport` lists."""
    content_files, caches, scene_paths, counts = [], [], {}, defaultdict(int)
    for scene_id in sorted(uris):
        scene_path = _scene_path_text(scene_file(uris[scene_id], config, staging), config.scenes_dir)
        scene_paths[scene_id] = scene_path
        episodes = []
        for action in sorted(a for a in actions if (scene_id, a) in ok):
            records = []
            for row in sorted(shards[scene_id, action], key=lambda r: r["shard_index"]):
                problems = verify_shard_against(row, layout)
                if problems:
                    raise DatasetError(f"dataset at {layout.root}: " + "; ".join(problems) + f"; {VERIFY_HINT}")
                records.extend(read_shard_records(layout.resolve(row["path"])))
            ids = np.array([r.episode_id for r in records], dtype=np.int64)
            if not np.array_equal(ids, np.arange(len(ids))):
                raise DatasetError(f"dataset at {layout.root}: {scene_id} {action} episode ids are not 0..{len(ids) - 1}")
            episodes.extend(habitat_episode(r, scene_path, config.numeric_ids, config.scene_dataset_config) for r in records)
            counts[action] += len(records)
            if clip_model is not None:
                embeddings = load_embeddings(layout.root, action, scene_id, clip_model)
                caches.append(staging.write(f"{split}/{GOAL_CACHE_DIR}/{action}/{scene_id}.npy",
                                            _npy_bytes(goal_cache(embeddings))))
        content_files.append(staging.write(f"{split}/{CONTENT_DIR}/{scene_id}{JSON_GZ}", json_gz_bytes({"episodes": episodes})))
    staging.write(f"{split}/{split}{JSON_GZ}", json_gz_bytes({"episodes": []}))
    return content_files, caches, scene_paths, counts

"""CLIP image embeddings of the goal images, stored beside the shards.

``a2data embed DATASET --clip-model RN50`` runs an open_clip image tower (with
its own preprocessing transform) over every shard's ``goal_image`` column and
writes, per shard::

    <root>/embeddings/<model>/info.json                                   model, weights, dim
    <root>/embeddings/<model>/<action>/<scene>/shard-00000.npy            (rows, D) float32
    <root>/embeddings/<model>/<action>/<scene>/shard-00000.json           shard sha256, rows, ids

``<model>`` is the open_clip model name with characters outside ``[A-Za-z0-9._-]``
replaced by ``_`` (``hf-hub:org/name`` → ``hf-hub_org_name``). Row ``i`` of a
``.npy`` is the shard's row ``i``; the sidecar records the shard's sha256 (as in
``meta/shards.parquet``), its row count and the first and last episode id. The
vectors are CLIP's raw ``encode_image`` output, *not* L2-normalised (the ZSON policy
normalises its goal input itself).

Both files are written atomically (hidden temporary name, fsync, rename); the
sidecar is written last and marks the shard done, so a killed run resumes: a
shard is skipped when its sidecar names the same shard sha256 and weights and
its ``.npy`` has the right shape.

Weights: a local file (``weights="path/to/file.pt"``), an open_clip pretrained
tag already in open_clip's cache (``pretrained="openai"``; nothing is downloaded
here: a missing tag raises :class:`~a2data.errors.InputError` saying how to fetch
it), or ``pretrained="none"``: random weights from a fixed torch seed, for tests.

torch and open_clip are imported inside the functions that need them, so
importing this module (and a2data) stays cheap. :func:`load_embeddings` needs
neither.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from .errors import DatasetError, InputError
from .atomic import atomic_write, sha256_file
from .humanize import rate_estimate
from .metadata import VERIFY_HINT, read_meta
from .shards import EMBEDDINGS_DIR, DatasetLayout, read_shard, verify_shard_against

EMBED_INFO_NAME = "info.json"
"""Per-model meta: model name, weights id, embedding dim."""
EMBEDDING_SUFFIX = ".npy"
SIDECAR_SUFFIX = ".json"
RANDOM_WEIGHTS = "none"
"""``pretrained`` value that asks for randomly initialised weights (tests, smoke runs)."""
RANDOM_WEIGHTS_SEED = 0
"""torch seed the random weights are drawn with, so random embeddings are reproducible."""
DEFAULT_PRETRAINED = "openai"
"""Tag used when neither weights file nor tag is given (ZSON uses CLIP RN50 ``openai``)."""
OPEN_CLIP_URL_CACHE = "~/.cache/clip"
"""Where open_clip keeps weights it downloaded from a URL (HF-hub weights live in the HF cache)."""
_NOT_PATH = re.compile(r"[^A-Za-z0-9._-]")


def model_dir_name(clip_model: str) -> str:
    """Folder name of a CLIP model: ``hf-hub:org/name`` → ``hf-hub_org_name``.

    >>> model_dir_name("ViT-B-32"), model_dir_name("hf-hub:timm/x")
    ('ViT-B-32', 'hf-hub_timm_x')
    """
    return _NOT_PATH.sub("_", clip_model)


@dataclass(frozen=True)
class EmbedConfig:
    """What ``a2data embed`` does; the CLI parses into this."""

    root: Path
    """Dataset directory (with ``meta/``)."""
    clip_model: str = "RN50"
    """open_clip model name (``open_clip.list_models()``); ZSON: ``RN50`` (1024-d)."""
    weights: Path | None = None
    """Local weights file given to ``create_model_and_transforms(model, pretrained=FILE)``."""
    pretrained: str | None = None
    """open_clip pretrained tag found in its cache, or ``"none"`` for random weights.
    Ignored when ``weights`` is given; default :data:`DEFAULT_PRETRAINED`."""
    device: str = "cpu"
    """torch device the image tower runs on (``cpu`` or ``cuda``)."""
    batch_size: int = 64
    """Goal images per forward pass."""
    actions: tuple[str, ...] = ()
    """Only shards of these actions (empty: all)."""
    scenes: tuple[str, ...] = ()
    """Only shards of these scene ids, e.g. ``procedural-3`` (empty: all)."""
    overwrite: bool = False
    """Recompute every shard even if its embeddings look complete, and allow replacing
    embeddings made with other weights."""
    cache_dir: Path | None = None
    """open_clip/HF cache folder to look for a pretrained tag in (None: their defaults)."""
    progress: bool = True
    """Show a tqdm progress bar over goal images."""

    def __post_init__(self) -> None:
        object.__setattr__(self, "root", Path(self.root))
        if self.batch_size < 1:
            raise InputError(f"--batch-size must be >= 1, got {self.batch_size}")
        check_device(self.device)
        if self.weights is not None:
            object.__setattr__(self, "weights", Path(self.weights))
            if not self.weights.is_file():
                raise InputError(missing_weights_file(self.weights))


@dataclass(frozen=True)
class EmbedResult:
    """What :func:`embed_dataset` did."""

    model_dir: Path
    dim: int
    embedded: int
    """Shards computed now."""
    skipped: int
    """Shards whose embeddings were already complete."""
    images: int = 0
    """Goal images encoded now."""
    info: dict = field(default_factory=dict)


# --------------------------------------------------------------------------- model


def _cached_weights(clip_model: str, tag: str, cache_dir: Path | None) -> Path | None:
    """Local file of an open_clip pretrained tag if it is in a cache, else None (never downloads)."""
    import open_clip

    cfg = open_clip.get_pretrained_cfg(clip_model, tag)
    if not cfg:
        return None
    if cfg.get("file"):
        return Path(cfg["file"]) if Path(cfg["file"]).is_file() else None
    hub = cfg.get("hf_hub", "")
    if hub:
        from huggingface_hub import try_to_load_from_cache

        model_id, filename = os.path.split(hub)
        from open_clip.constants import HF_SAFE_WEIGHTS_NAME, HF_WEIGHTS_NAME

        names = [filename] if filename else [HF_SAFE_WEIGHTS_NAME, HF_WEIGHTS_NAME]
        if filename.endswith((".bin", ".pth")):
            names.insert(0, filename[:-4] + ".safetensors")
        for name in names:
            found = try_to_load_from_cache(model_id, name, cache_dir=str(cache_dir) if cache_dir else None)
            if isinstance(found, str) and os.path.isfile(found):
                return Path(found)
    url = cfg.get("url", "")
    if url:
        local = Path(cache_dir or os.path.expanduser(OPEN_CLIP_URL_CACHE)) / os.path.basename(url)
        if local.is_file():
            return local
    return None


CLIP_WEIGHTS_FILE = "weights/RN50-openai/open_clip_pytorch_model.bin"
"""Where the README's Weights section puts ZSON's CLIP (RN50, OpenAI's weights)."""
CLIP_WEIGHTS_FETCH = ("python -c \"from huggingface_hub import hf_hub_download as get; "
                      "print(get('timm/resnet50_clip.openai', 'open_clip_pytorch_model.bin', local_dir='weights/RN50-openai'))\"")
"""One command that downloads it there on a machine with internet access."""


def missing_weights_file(path: Path | str, flag: str = "--clip-weights") -> str:
    """The error for a weights file that is not there: what it is and how to get it."""
    return (f"{flag} {path}: no such file. ZSON's CLIP (RN50, OpenAI's weights) is fetched on a machine with internet "
            f"access with `{CLIP_WEIGHTS_FETCH}` (it writes {CLIP_WEIGHTS_FILE}); copy it here and pass its path "
            f"(README: Weights). --clip-pretrained none gives random weights (tests only)")


def _missing_weights_message(clip_model: str, tag: str) -> str:
    import open_clip

    tags = open_clip.list_pretrained_tags_by_model(clip_model)
    known = f"known tags for {clip_model}: {', '.join(tags)}" if tags else f"open_clip knows no pretrained tags for {clip_model}"
    return (
        f"CLIP weights {clip_model}/{tag} are not in open_clip's cache and cannot be downloaded here ({known}). "
        f"Fetch them on a machine with internet access with "
        f"`python -c \"import open_clip; open_clip.create_model_and_transforms('{clip_model}', pretrained='{tag}')\"` "
        f"and copy the Hugging Face cache (~/.cache/huggingface/hub) here, or pass the weights file with "
        f"--clip-weights FILE; --clip-pretrained none gives random weights (tests only)"
    )


def check_device(device: str, flag: str = "--device", allow_auto: bool = False) -> None:
    """:class:`InputError` unless ``device`` is a torch device this machine has (``auto`` where allowed)."""
    if device == "cpu" or allow_auto and device == "auto":
        return  # no torch import for the default
    import torch

    try:
        parsed = torch.device(device)
    except (RuntimeError, ValueError, TypeError):
        parsed = None
    if parsed is None or parsed.type not in ("cpu", "cuda"):
        raise InputError(f"{flag} {device!r}: expected cpu, cuda or cuda:N" + (" or auto" if allow_auto else ""))
    if parsed.type == "cuda":
        count = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if count == 0:
            raise InputError(f"{flag} {device}: this machine has no CUDA GPU torch can use; use --device cpu")
        if parsed.index is not None and parsed.index >= count:
            raise InputError(f"{flag} {device}: this machine has {count} CUDA GPU(s) (cuda:0..cuda:{count - 1})")


def load_clip(clip_model: str, weights: Path | None = None, pretrained: str | None = None,
              device: str = "cpu", cache_dir: Path | None = None):
    """Build an open_clip model offline → ``(model in eval mode, preprocess, weights_meta)``.

    ``weights_meta`` is ``{"source": "file"|"tag"|"random", "tag"?, "sha256"?, "path"?}``.
    Raises :class:`InputError` for an unknown model or weights that are not here.
    """
    import open_clip
    import torch

    if clip_model not in open_clip.list_models() and not clip_model.startswith("hf-hub:"):
        raise InputError(f"--clip-model {clip_model!r} is not an open_clip model (see open_clip.list_models())")
    kwargs: dict[str, Any] = {}
    if weights is not None:
        path = Path(weights)
        if not path.is_file():
            raise InputError(missing_weights_file(path))
        meta = {"source": "file", "path": str(path), "sha256": sha256_file(path)}
        source: str | None = str(path)
    elif (pretrained or DEFAULT_PRETRAINED).lower() == RANDOM_WEIGHTS:
        meta, source = {"source": "random", "seed": RANDOM_WEIGHTS_SEED}, None
        torch.manual_seed(RANDOM_WEIGHTS_SEED)
    else:
        tag = pretrained or DEFAULT_PRETRAINED
        path = _cached_weights(clip_model, tag, cache_dir)
        if path is None:
            raise InputError(_missing_weights_message(clip_model, tag))
        cfg = open_clip.get_pretrained_cfg(clip_model, tag)
        kwargs["force_quick_gelu"] = bool(cfg.get("quick_gelu", False))
        meta = {"source": "tag", "tag": tag, "path": str(path), "sha256": sha256_file(path)}
        source = str(path)
    try:
        model, _, preprocess = open_clip.create_model_and_transforms(clip_model, pretrained=source, device=device, **kwargs)
    except (RuntimeError, OSError, KeyError, ValueError, EOFError, pickle.UnpicklingError) as e:
        raise InputError(f"cannot build CLIP {clip_model} from {source or 'random weights'}: not a weights file of this model ({type(e).__name__}: {str(e)[:200]})") from None
    model.eval()
    return model, preprocess, meta


def encode_images(model, preprocess, images: list[bytes], device: str = "cpu") -> np.ndarray:
    """Encoded goal images (PNG/JPEG bytes) → (n, D) float32 CLIP image embeddings (not normalised)."""
    import torch
    from PIL import Image

    from .images import decode_png

    batch = torch.stack([preprocess(Image.fromarray(decode_png(b))) for b in images]).to(device)
    with torch.no_grad():
        return model.encode_image(batch).float().cpu().numpy().astype(np.float32)


# --------------------------------------------------------------------------- layout


def embeddings_root(root: Path | str) -> Path:
    return Path(root) / EMBEDDINGS_DIR


def embedding_path(root: Path | str, clip_model: str, action: str, scene_id: str, shard_index: int) -> Path:
    """``.npy`` file of one shard's embeddings (the sidecar has the same stem, ``.json``)."""
    shard = DatasetLayout(Path(root)).shard_path(action, scene_id, shard_index)
    return embeddings_root(root) / model_dir_name(clip_model) / action / scene_id / (shard.stem + EMBEDDING_SUFFIX)


def _write_npy(path: Path, array: np.ndarray) -> str:
    def write(tmp: Path) -> None:
        with open(tmp, "wb") as f:
            np.save(f, array, allow_pickle=False)
    return atomic_write(path, write)


def _write_json(path: Path, value: dict) -> str:
    text = json.dumps(value, indent=1, sort_keys=True) + "\n"
    return atomic_write(path, lambda tmp: tmp.write_text(text, encoding="utf-8"))


def _read_json(path: Path) -> dict | None:
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError, RecursionError):
        return None
    return value if isinstance(value, dict) else None


def _is_complete(npy: Path, row: dict, weights_id: str, dim: int | None) -> bool:
    sidecar = _read_json(npy.with_suffix(SIDECAR_SUFFIX))
    if sidecar is None or sidecar.get("shard_sha256") != row["sha256"] or sidecar.get("weights") != weights_id:
        return False
    try:
        array = np.load(npy, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError):
        return False
    return array.dtype == np.float32 and array.shape[0] == row["rows"] and (dim is None or array.shape[1] == dim)


def weights_id(meta: dict) -> str:
    """Short identity of the weights: ``sha256:<hex>`` of a file, or ``random:<seed>``."""
    return f"sha256:{meta['sha256']}" if "sha256" in meta else f"random:{meta.get('seed', RANDOM_WEIGHTS_SEED)}"


# --------------------------------------------------------------------------- embed


def embed_dataset(config: EmbedConfig, progress: Callable[[int], None] | None = None,
                  log: Callable[[str], None] | None = None) -> EmbedResult:
    """Embed every goal image of the dataset (see the module docstring); resumable.

    ``log`` (e.g. ``print``) gets what is to do before the model loads and, after the
    first batch, the time the rest will take at that speed."""
    layout = DatasetLayout(config.root)
    if not layout.info_path.is_file():
        raise DatasetError(f"no dataset at {config.root} ({layout.info_path} missing)")
    from .outputs import refuse_links

    refuse_links(layout.root, "the dataset")
    rows = sorted(read_meta(layout).shards, key=lambda r: (r["action"], r["scene_id"], r["shard_index"]))
    if config.actions:
        unknown = sorted(set(config.actions) - {r["action"] for r in rows})
        if unknown:
            raise InputError(f"dataset at {config.root} has no {', '.join(unknown)} shards")
        rows = [r for r in rows if r["action"] in config.actions]
    if config.scenes:
        unknown = sorted(set(config.scenes) - {r["scene_id"] for r in rows})
        if unknown:
            have = sorted({r["scene_id"] for r in rows})
            kind = f"{'/'.join(config.actions)} " if config.actions else ""
            raise InputError(f"dataset at {config.root} has no {kind}shards of scene(s) "
                             f"{', '.join(unknown)} (it has {len(have)}: {', '.join(have[:5])}{' ...' if len(have) > 5 else ''})")
        rows = [r for r in rows if r["scene_id"] in config.scenes]
    model_dir = embeddings_root(config.root) / model_dir_name(config.clip_model)
    if log is not None:
        log(f"a2data embed: {sum(r['rows'] for r in rows)} goal images in {len(rows)} shard(s) of "
            f"{len({r['scene_id'] for r in rows})} scene(s); loading CLIP {config.clip_model} on {config.device}")
    model, preprocess, meta = load_clip(config.clip_model, config.weights, config.pretrained, config.device, config.cache_dir)
    wid = weights_id(meta)
    info_path = model_dir / EMBED_INFO_NAME
    old = _read_json(info_path)
    if old is not None and old.get("weights") != wid and not config.overwrite:
        raise InputError(f"{model_dir} holds {config.clip_model} embeddings of other weights ({old.get('weights')}, "
                         f"now {wid}); pass --overwrite to replace them")
    dim = old.get("dim") if old is not None and old.get("weights") == wid else None
    todo = [r for r in rows if config.overwrite or not _is_complete(
        embedding_path(config.root, config.clip_model, r["action"], r["scene_id"], r["shard_index"]), r, wid, dim)]
    total = sum(r["rows"] for r in todo)
    bar = None
    if config.progress and progress is None:
        from tqdm import tqdm

        bar = tqdm(total=total, unit="img", desc=f"embed {config.clip_model}")
        progress = bar.update
    say = (bar.write if bar is not None else log) if log is not None else None
    if say is not None and len(todo) < len(rows):
        say(f"  {len(rows) - len(todo)} shard(s) already embedded with these weights; {total} images to go")
    images = 0
    started = None
    try:
        for row in todo:
            problems = verify_shard_against(row, layout)
            if problems:
                raise DatasetError(f"dataset at {config.root}: " + "; ".join(problems) + f"; {VERIFY_HINT}")
            table = read_shard(layout.resolve(row["path"])).select(["episode_id", "goal_image"])
            goal_bytes = table.column("goal_image").combine_chunks().field("bytes").to_pylist()
            ids = table.column("episode_id").to_numpy()
            parts = []
            for start in range(0, len(goal_bytes), config.batch_size):
                chunk = goal_bytes[start : start + config.batch_size]
                if started is None:
                    started = time.perf_counter()
                parts.append(encode_images(model, preprocess, chunk, config.device))
                if progress is not None:
                    progress(len(chunk))
                if say is not None and images == 0 and start == 0 and total > len(chunk):
                    hint = " (--device cuda on a GPU)" if config.device == "cpu" else ""
                    say(f"  {rate_estimate(len(chunk), time.perf_counter() - started, total, 'images')} "
                        f"on {config.device}{hint}")
            array = np.concatenate(parts) if parts else np.zeros((0, dim or 0), np.float32)
            dim = int(array.shape[1])
            if not (old is not None and old.get("weights") == wid and old.get("dim") == dim):
                old = {"clip_model": config.clip_model, "weights": wid, "weights_meta": meta, "dim": dim,
                       "normalized": False, "preprocess": repr(preprocess)}
                _write_json(info_path, old)
            npy = embedding_path(config.root, config.clip_model, row["action"], row["scene_id"], row["shard_index"])
            _write_npy(npy, array)
            _write_json(npy.with_suffix(SIDECAR_SUFFIX), {
                "shard": row["path"], "shard_sha256": row["sha256"], "rows": int(row["rows"]), "weights": wid,
                "first_episode_id": int(ids[0]) if len(ids) else None, "last_episode_id": int(ids[-1]) if len(ids) else None,
            })
            images += len(goal_bytes)
    finally:
        if bar is not None:
            bar.close()
    info = _read_json(info_path) or {}
    return EmbedResult(model_dir, int(info.get("dim", dim or 0)), len(todo), len(rows) - len(todo), images, info)


# --------------------------------------------------------------------------- read


def embedding_models(dataset_root: Path | str) -> list[str]:
    """Model folder names with an ``info.json`` under ``<root>/embeddings``."""
    base = embeddings_root(dataset_root)
    return sorted(p.parent.name for p in base.glob(f"*/{EMBED_INFO_NAME}")) if base.is_dir() else []


def embedding_info(dataset_root: Path | str, clip_model: str | None = None) -> dict:
    """``info.json`` of the embeddings of ``clip_model`` (None: the only model there)."""
    models = embedding_models(dataset_root)
    if clip_model is None:
        if len(models) != 1:
            have = ", ".join(models) if models else "none"
            raise DatasetError(f"dataset at {dataset_root}: expected embeddings of exactly one CLIP model, found {have}; "
                               f"run `a2data embed {dataset_root} --clip-model RN50` or name the model")
        name = models[0]
    else:
        name = model_dir_name(clip_model)
    info = _read_json(embeddings_root(dataset_root) / name / EMBED_INFO_NAME)
    if info is None:
        raise DatasetError(f"dataset at {dataset_root}: no embeddings of {clip_model} (have {', '.join(models) or 'none'}); "
                           f"run `a2data embed {dataset_root} --clip-model {clip_model}`")
    return info


def load_embeddings(dataset_root: Path | str, action: str, scene_id: str, clip_model: str | None = None) -> np.ndarray:
    """(N, D) float32 goal embeddings of one (action, scene), row ``i`` = episode id ``i``.

    Checks that every shard of the (action, scene) in ``meta/shards.parquet`` has a
    complete embedding file made for that very shard (sha256) and raises
    :class:`DatasetError` saying which ``a2data embed`` run is missing otherwise.
    """
    root = Path(dataset_root)
    info = embedding_info(root, clip_model)
    model = info["clip_model"]
    rows = sorted((r for r in read_meta(DatasetLayout(root)).shards
                   if r["action"] == action and r["scene_id"] == scene_id), key=lambda r: r["shard_index"])
    if not rows:
        raise DatasetError(f"dataset at {root} has no {action} shards of scene {scene_id!r}")
    parts, next_id = [], 0
    for row in rows:
        npy = embedding_path(root, model, action, scene_id, row["shard_index"])
        if not _is_complete(npy, row, info["weights"], info["dim"]):
            raise DatasetError(f"{npy}: missing, incomplete or made for another version of {row['path']}; "
                               f"run `a2data embed {root} --clip-model {model}`")
        sidecar = _read_json(npy.with_suffix(SIDECAR_SUFFIX)) or {}
        if row["rows"] and sidecar.get("first_episode_id") != next_id:
            raise DatasetError(f"{npy}: starts at episode {sidecar.get('first_episode_id')}, expected {next_id}")
        parts.append(np.load(npy, allow_pickle=False))
        next_id += int(row["rows"])
    return np.ascontiguousarray(np.concatenate(parts), dtype=np.float32)


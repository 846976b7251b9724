"""VLN-CE episode files as ``a2train vln-eval --vlnce`` reads them (R2R-Habitat, RxR-Habitat, FG-R2R).

Layouts (:data:`LAYOUTS`):

- ``r2r``, ``R2R_VLNCE_v1-3_preprocessed``: ``<split>/<split>.json.gz`` =
  ``{"episodes": [...], "instruction_vocab": {...}}``, ground truth in
  ``<split>/<split>_gt.json.gz`` = ``{"<episode_id>": {"locations", "actions", "forward_steps"}}``
  (``a2data export vlnce`` writes this layout);
- ``rxr``, ``RxR_VLNCE_v0``: ``<split>/<split>_<role>.json.gz`` = ``{"episodes": [...]}``
  whose instructions carry a ``language`` (``en-US``, ``en-IN``, ``hi-IN``, ``te-IN``),
  ground truth in ``<split>/<split>_<role>_gt.json.gz``.

An episode needs ``episode_id``, ``scene_id``, ``start_position`` (3), ``start_rotation``
(4, ``[x, y, z, w]``), ``goals[0].position`` (3), ``reference_path`` ((n, 3)) and
``instruction.instruction_text``; its ground truth needs ``locations`` ((m, 3)). The scene
is found as habitat finds it: ``scene_id`` relative to ``--scenes-dir`` (absolute as is);
an MP3D scan ``mp3d/<scan>/<scan>.glb`` is read through the ``<scan>.house`` beside it
(regions, objects), any other mesh as a mesh (with its ``.regions.json`` sidecar when
there is one, as ``a2data scene --export`` writes). The level played on is ``info.level``
when the file has it (our exports), else the navigable floor nearest the start's height.

Gold sub-tasks: ``info.subtasks`` of our exports (each ending at its ``path_end`` point of
the reference path), or FG-R2R's sub-instructions (:func:`read_fgr2r`); real R2R and RxR
files carry none (run them with ``--subtasks rules`` / ``llm``).

m_s defaults to the paper's: 100 on R2R, 50 on RxR (:func:`default_max_subtask_steps`).
The expert row walks the ground-truth ``locations`` themselves.
"""

from __future__ import annotations

import gzip
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from a2data.errors import InputError
from a2data.jsontypes import parse_json

LAYOUTS = ("r2r", "rxr")
MAX_SUBTASK_STEPS = {"r2r": 100, "rxr": 50}
"""m_s per layout (the paper, §4)."""
OBJECT_ACTIONS = ("goTo", "goPast")
"""Actions whose landmark is an object; the others name a region (the paper's sub-task types)."""
MAX_PROBLEMS = 10
"""Bad episodes listed in one error before "and N more"."""


def default_max_subtask_steps(layout: str) -> int:
    return MAX_SUBTASK_STEPS[layout]


@dataclass(frozen=True)
class BenchmarkEpisode:
    """The parts of a VLN-CE episode the evaluator plays (the fields of
    :class:`a2data.shards.EpisodeRecord` it reads)."""

    scene_id: str
    """Our scene id (``info.scene`` of our exports, else the scene file's stem: the MP3D scan)."""
    episode_id: int
    """``info.episode_index`` of our exports, else the file's ``episode_id``."""
    level: int | None
    start_position: np.ndarray
    start_rotation: np.ndarray
    goal_position: np.ndarray
    path: np.ndarray
    """(n, 3) ``reference_path``."""
    expert_actions: np.ndarray
    """The ground truth's ``actions`` (empty when it has none)."""
    file_episode_id: object
    """``episode_id`` as the file writes it (the ground truth's key)."""


@dataclass(frozen=True)
class GoldSubTask:
    """A gold sub-task of a VLN-CE episode (the fields of :class:`a2data.vln.record.VLNSubTask` the evaluator reads)."""

    action: str
    landmark: str
    kind: str
    span: tuple[int, int]
    goal_position: np.ndarray
    goal_image: bytes | None = None


@dataclass(frozen=True, eq=False)
class BenchmarkRecord:
    episode: BenchmarkEpisode
    instruction: str
    subtasks: tuple[GoldSubTask, ...]
    gt_locations: np.ndarray
    """(m, 3) the ground truth's ``locations``."""
    scene_uri: str


@dataclass(frozen=True, eq=False)
class Benchmark:
    """The episodes of one VLN-CE file, their ground truth and scenes."""

    path: Path
    layout: str
    records: tuple[BenchmarkRecord, ...]

    def scene_maps(self, scene_id: str, agent):
        """(scene, navigable maps) of a scene the episodes name, built with the default settings."""
        from a2data.navmap import NavMapConfig, build_navmaps
        from a2data.scenes import load_scene

        uri = next(r.scene_uri for r in self.records if r.episode.scene_id == scene_id)
        scene = load_scene(uri)
        return scene, build_navmaps(scene, agent, NavMapConfig())


def read_json_gz(path: Path, what: str):
    try:
        with gzip.open(path, "rt", encoding="utf-8") as f:
            text = f.read()
    except FileNotFoundError:
        raise InputError(f"{path}: no such {what} file") from None
    except (OSError, EOFError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: not a gzipped JSON {what} file ({e})") from None
    return parse_json(text, str(path))


def gt_path(path: Path) -> Path:
    """``<name>.json.gz`` → ``<name>_gt.json.gz`` beside it (VLN-CE's naming, R2R and RxR)."""
    name = path.name
    stem = name[:-len(".json.gz")] if name.endswith(".json.gz") else path.stem
    return path.with_name(f"{stem}_gt.json.gz")


def resolve_scene(scene_id: str, scenes_dir: Path | None) -> str:
    """The scene URI of an episode's ``scene_id``, as habitat resolves it (see the module docstring)."""
    path = Path(scene_id)
    if not path.is_absolute():
        if scenes_dir is None:
            raise InputError(f"scene_id {scene_id!r} is relative: pass --scenes-dir (habitat's scenes_dir, the folder "
                             f"holding mp3d/<scan>/<scan>.glb)")
        path = Path(scenes_dir) / path
    house = path.with_suffix(".house")
    if house.is_file():
        return f"mp3d:{house}"
    if path.is_file():
        return str(path)
    raise InputError(f"scene_id {scene_id!r}: neither {path} nor {house} exists (habitat reads "
                     f"<scenes-dir>/<scene_id>; MP3D scans need <scan>.house beside <scan>.glb)")


def _vector(value, size: int | None):
    array = np.asarray(value, dtype=np.float64)
    if size is None:
        ok = array.ndim == 2 and array.shape[1] == 3 and len(array) > 0
    else:
        ok = array.shape == (size,)
    return array if ok and np.isfinite(array).all() else None


def _language_matches(language: str, wanted: str) -> bool:
    return language == wanted or language.split("-")[0] == wanted


def _gold_from_info(info: dict, path: np.ndarray) -> tuple[GoldSubTask, ...] | str:
    """Gold sub-tasks of our export's ``info.subtasks``, or what is wrong with them."""
    out = []
    for k, s in enumerate(info.get("subtasks") or []):
        try:
            end = int(s["path_end"])
            if not 0 <= end < len(path):
                return f"info.subtasks[{k}].path_end {end} outside the reference path's {len(path)} points"
            out.append(GoldSubTask(str(s["action"]), str(s["landmark"]), str(s["kind"]),
                                   (int(s["span"][0]), int(s["span"][1])), path[end]))
        except (KeyError, TypeError, ValueError, IndexError):
            return f"info.subtasks[{k}]: expected action, landmark, kind, span and path_end"
    return tuple(out)


def read_benchmark(path: Path, scenes_dir: Path | None = None, gt: Path | None = None, language: str | None = None,
                   fgr2r: Path | None = None) -> Benchmark:
    """The episodes of a VLN-CE file with their ground truth; one :class:`InputError`
    naming the file and every bad episode (up to :data:`MAX_PROBLEMS`)."""
    path = Path(path)
    document = read_json_gz(path, "VLN-CE episodes")
    episodes = document.get("episodes") if isinstance(document, dict) else None
    if not isinstance(episodes, list):
        raise InputError(f"{path}: expected {{\"episodes\": [...]}} (R2R_VLNCE_v1-3_preprocessed or RxR_VLNCE_v0 layout)")
    rxr = any(isinstance(e, dict) and isinstance(e.get("instruction"), dict) and "language" in e["instruction"]
              for e in episodes)
    layout = "rxr" if rxr else "r2r"
    if language is not None and not rxr:
        raise InputError(f"{path}: --language {language}: the file's instructions carry no language (an R2R file)")
    if fgr2r is not None and rxr:
        raise InputError(f"{path}: --fgr2r goes with R2R files; this one is RxR")
    truth_path = Path(gt) if gt is not None else gt_path(path)
    truth = read_json_gz(truth_path, "VLN-CE ground-truth")
    if not isinstance(truth, dict):
        raise InputError(f"{truth_path}: expected {{\"<episode_id>\": {{\"locations\": [...]}}}}")
    chunks = read_fgr2r(fgr2r) if fgr2r is not None else None
    problems, records, uris = [], [], {}
    for i, e in enumerate(episodes):
        where = f"episode {i}" + (f" (episode_id {e.get('episode_id')!r})" if isinstance(e, dict) else "")
        if not isinstance(e, dict):
            problems.append(f"{where}: expected an object")
            continue
        instruction = e.get("instruction")
        text = instruction.get("instruction_text") if isinstance(instruction, dict) else None
        if rxr and language is not None and not _language_matches(str(instruction.get("language", "")), language):
            continue
        start, rotation = _vector(e.get("start_position"), 3), _vector(e.get("start_rotation"), 4)
        goals = e.get("goals")
        goal = _vector(goals[0].get("position"), 3) if isinstance(goals, list) and goals and isinstance(goals[0], dict) else None
        reference = _vector(e.get("reference_path"), None)
        bad = [name for name, value in (("start_position (3 numbers)", start), ("start_rotation (4 numbers, [x, y, z, w])", rotation),
                                        ("goals[0].position (3 numbers)", goal), ("reference_path ((n, 3) numbers)", reference))
               if value is None]
        if not isinstance(text, str):
            bad.append("instruction.instruction_text (a string)")
        if not isinstance(e.get("scene_id"), str):
            bad.append("scene_id (a string)")
        if "episode_id" not in e:
            bad.append("episode_id")
        if bad:
            problems.append(f"{where}: missing or invalid {', '.join(bad)}")
            continue
        entry = truth.get(str(e["episode_id"]))
        locations = _vector(entry.get("locations"), None) if isinstance(entry, dict) else None
        if locations is None:
            problems.append(f"{where}: {truth_path} has no finite (m, 3) 'locations' for it")
            continue
        actions = np.asarray(entry.get("actions", []), dtype=np.int64).reshape(-1)
        scene_id = e["scene_id"]
        if scene_id not in uris:
            try:
                uris[scene_id] = resolve_scene(scene_id, scenes_dir)
            except InputError as error:
                problems.append(f"{where}: {error}")
                continue
        info = e.get("info") if isinstance(e.get("info"), dict) else {}
        if chunks is not None:
            gold = fgr2r_subtasks(chunks, e, reference)
        else:
            gold = _gold_from_info(info, reference)
        if isinstance(gold, str):
            problems.append(f"{where}: {gold}")
            continue
        ours = isinstance(info.get("scene"), str) and isinstance(info.get("episode_index"), int)
        episode = BenchmarkEpisode(
            scene_id=info["scene"] if ours else Path(scene_id).stem,
            episode_id=int(info["episode_index"]) if ours else _int_id(e["episode_id"], i),
            level=int(info["level"]) if isinstance(info.get("level"), int) else None,
            start_position=start, start_rotation=rotation, goal_position=goal, path=reference,
            expert_actions=actions, file_episode_id=e["episode_id"])
        records.append(BenchmarkRecord(episode, text, gold, locations, uris[scene_id]))
    if problems:
        more = f"; and {len(problems) - MAX_PROBLEMS} more" if len(problems) > MAX_PROBLEMS else ""
        raise InputError(f"{path}: " + "; ".join(problems[:MAX_PROBLEMS]) + more)
    if not records:
        raise InputError(f"{path}: no episodes" + (f" in language {language!r}" if language else ""))
    return Benchmark(path, layout, tuple(records))


def _int_id(value, index: int) -> int:
    try:
        return int(value)
    except (TypeError, ValueError):
        return index


# --- FG-R2R ---------------------------------------------------------------------------------


def _normal(text: str) -> str:
    return " ".join(text.lower().split())


def read_fgr2r(path: Path) -> dict:
    """FG-R2R (Hong et al. 2020) as ``{(path_id, instruction text): [(sub-instruction, (start, end)), ...]}``.

    The file is R2R's JSON list with, per path, ``new_instructions`` (per instruction, its
    sub-instructions as token lists; FG-R2R stores this as the text of a Python list) and
    ``chunk_view`` (per instruction, ``[start, end]`` of each sub-instruction: 1-based,
    inclusive indices of the path's viewpoints, which VLN-CE's ``reference_path`` keeps)."""
    import ast

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise InputError(f"{path}: cannot read FG-R2R JSON: {e}") from None
    items = parse_json(text, str(path))
    if not isinstance(items, list):
        raise InputError(f"{path}: expected FG-R2R's JSON list of paths")
    out, problems = {}, []
    for i, item in enumerate(items):
        try:
            subs = item["new_instructions"]
            subs = ast.literal_eval(subs) if isinstance(subs, str) else subs
            views = item["chunk_view"]
            for text, tokens, spans in zip(item["instructions"], subs, views, strict=True):
                if len(tokens) != len(spans):
                    raise ValueError(f"{len(tokens)} sub-instructions, {len(spans)} chunk_view spans")
                pieces = [(" ".join(t) if isinstance(t, list) else str(t), (int(s[0]), int(s[1]))) for t, s in zip(tokens, spans)]
                out[(int(item["path_id"]), _normal(text))] = pieces
        except (KeyError, TypeError, ValueError, SyntaxError) as e:
            problems.append(f"path {i} (path_id {item.get('path_id') if isinstance(item, dict) else '?'}): "
                            f"expected path_id, instructions, new_instructions and chunk_view of the same lengths ({e})")
    if problems:
        raise InputError(f"{path}: " + "; ".join(problems[:MAX_PROBLEMS]))
    return out


def fgr2r_subtasks(chunks: dict, episode: dict, reference: np.ndarray) -> tuple[GoldSubTask, ...] | str:
    """Gold sub-tasks of a VLN-CE R2R episode from its FG-R2R sub-instructions, or what is wrong.

    The episode is found by (``trajectory_id`` = R2R ``path_id``, instruction text). Each
    sub-instruction becomes one sub-task ending at its chunk's last viewpoint; its
    (action, landmark) is the last the rule parser reads in it (the chunk's end is where
    its last clause leads), goTo with the whole sub-instruction when it reads none."""
    from .rules import parse_rules

    text = episode["instruction"]["instruction_text"]
    pieces = chunks.get((_int_id(episode.get("trajectory_id"), -1), _normal(text)))
    if pieces is None:
        return f"no FG-R2R path with path_id {episode.get('trajectory_id')!r} and this instruction text"
    out, cursor = [], 0
    for sub, (_, end) in pieces:
        if not 1 <= end <= len(reference):
            return f"FG-R2R chunk end {end} outside the reference path's {len(reference)} viewpoints"
        parsed = parse_rules(sub)
        action, landmark = (parsed[-1].action, parsed[-1].landmark) if parsed else ("goTo", sub)
        start = _normal(text).find(_normal(sub), cursor)
        span = (start, start + len(sub)) if start >= 0 else (0, 0)
        cursor = max(cursor, span[1])
        kind = "object" if action in OBJECT_ACTIONS else "region"
        out.append(GoldSubTask(action, landmark, kind, span, reference[end - 1]))
    return tuple(out)

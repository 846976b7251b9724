"""Export VLN episodes to VLN-CE's R2R-Habitat layout (``a2data export vlnce``).

::

    <out>/<split>/<split>.json.gz      {"episodes": [...], "instruction_vocab": {...}}
    <out>/<split>/<split>_gt.json.gz   {"<episode_id>": {"locations", "forward_steps", "actions"}}
    <out>/scenes/<scene>.glb           generated scenes, as for the habitat export

Episodes carry only the keys VLN-CE's ``VLNEpisode`` accepts (:data:`EPISODE_KEYS`):
``episode_id`` and ``trajectory_id`` (integers from 1, one instruction per path, in
(scene, episode) order), ``scene_id``, ``start_position``, ``start_rotation``,
``goals`` ``[{"position", "radius": 3.0}]``, ``reference_path`` (the stored path),
``instruction`` ``{"instruction_text", "instruction_tokens"}`` and ``info``: the
geodesic distance (VLN-CE reads it), our scene and episode id and the sub-task
annotations (action, landmark, kind, span of the text, span of the reference path,
goal-image pose). Tokens are those of habitat's ``VocabDict.tokenize_and_index`` in
habitat-lab ≤ 0.2 (VLN-CE pins habitat-lab 0.1.7): lower case, `` 's`` split off,
commas and question marks dropped, split on ``[^\\w-]+`` keeping the punctuation,
``<unk>`` for words not in the vocabulary (habitat-lab 0.3.3's default splits before
every ``'`` and ``s`` instead: see :func:`tokenize`); ``instruction_tokens`` is padded with ``<pad>`` (index 0) to
``max_tokens`` as in VLN-CE's R2R files. The ground-truth file holds, per episode, the
expert's actions replayed with the simulator's motion model (``locations`` one per
pose, ``forward_steps`` the number of MOVE_FORWARD).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..agent import MOVE_FORWARD, quaternion_to_yaw
from ..errors import DatasetError, InputError
from ..export import JSON_GZ, _check_split_dir, _scene_files, _manifest_folder, check_output_options, _scene_path_text, \
    _split_name, json_gz_bytes, scene_file
from ..scenes.uri import parse_uri
from ..metadata import read_meta
from ..outputs import Staging
from ..shards import DatasetLayout, verify_shard_against
from ..sim import replay_actions
from .chain import VLN_ACTION
from .record import VLNRecord, read_vln_shard

EPISODE_KEYS = ("episode_id", "trajectory_id", "scene_id", "start_position", "start_rotation", "goals",
                "reference_path", "instruction", "info")
"""Top-level keys of an exported episode (all accepted by VLN-CE's ``VLNEpisode``)."""
PAD_TOKEN, UNK_TOKEN = "<pad>", "<unk>"
"""habitat ``VocabDict``'s padding and unknown-word tokens (indices 0 and 1 here)."""
SPLIT_REGEX = re.compile(r"([^\w-]+)")
"""habitat's ``SENTENCE_SPLIT_REGEX``."""
KEEP_TOKENS = ("'s",)
"""Split off before a word (habitat-lab ≤ 0.2's ``keep=["'s"]``; see :func:`tokenize`)."""
REMOVE_TOKENS = (",", "?")
"""Deleted before splitting (habitat's ``remove``)."""


@dataclass(frozen=True)
class VLNCEExportConfig:
    """What ``a2data export vlnce`` writes; the CLI parses into this."""

    dataset: Path
    """The a2data dataset holding ``vln`` episodes."""
    out: Path
    """Folder the R2R-Habitat layout is written to."""
    split: str | None = None
    """Split name; None: the stem of the vln build's manifest (``train`` if none is recorded)."""
    data_root: Path | None = None
    """Folder relative scene URIs resolve against (as given to ``a2data build``)."""
    scenes_dir: Path | None = None
    """Write ``scene_id`` relative to this folder (habitat's ``scenes_dir``); None: absolute paths."""
    scene_files: str = "source"
    """``source``: reference loadable source meshes, export generated scenes; ``export``: export every scene."""
    max_tokens: int = 200
    """``instruction_tokens`` are padded to this length (VLN-CE's R2R: 200); longer instructions are an error."""
    turn_deg: float = 15.0
    """Turn angle (degrees) the ground-truth actions assume: VLN-CE's R2R and RxR configs turn
    15°; the dataset's own expert (its agent's ``turn_deg``, ZSON's 30°) is replayed as is when
    they agree, else the expert walks the reference path again with this turn."""
    overwrite: bool = False
    """Replace ``<out>/<split>`` if it exists."""

    def __post_init__(self) -> None:
        check_output_options(self.scene_files, self.split)
        if self.max_tokens < 1:
            raise InputError(f"--max-tokens must be >= 1, got {self.max_tokens}")
        if not 0 < self.turn_deg <= 180:
            raise InputError(f"--turn-deg must be in (0, 180], got {self.turn_deg}")


def tokenize(text: str, keep=KEEP_TOKENS, remove=REMOVE_TOKENS) -> list[str]:
    """habitat's ``tokenize``, step by step: lower case; a space put before each entry of
    ``keep``; each entry of ``remove`` deleted; split on :data:`SPLIT_REGEX`, keeping the
    separators; blanks dropped.

    The default ``keep`` is the one-entry list habitat-lab ≤ 0.2 (VLN-CE pins 0.1.7) uses:
    ``'s`` is split off a word (and the split regex then cuts it into ``'`` and ``s``).
    habitat-lab 0.3.3 writes ``keep=("'s")``, a plain string, and its loop puts a space
    before every ``'`` and every ``s``: pass ``keep="'s"`` for its tokens ("past" → "pa",
    "st"; "stairs" → "stair", "s").

    >>> tokenize("Exit the bedroom, then stop.")
    ['exit', 'the', 'bedroom', 'then', 'stop', '.']
    >>> tokenize("Go past the chair's stairs?")
    ['go', 'past', 'the', 'chair', "'", 's', 'stairs']
    >>> tokenize("Go past the chair's stairs?", keep="'s")
    ['go', 'pa', 'st', 'the', 'chair', "'", 's', 'stair', 's']
    """
    text = text.lower()
    for token in keep:
        text = text.replace(token, " " + token)
    for token in remove:
        text = text.replace(token, "")
    return [t.strip() for t in SPLIT_REGEX.split(text) if t.strip()]


def instruction_vocab(texts: list[str]) -> dict:
    """VLN-CE's ``instruction_vocab`` of the instructions: ``<pad>``, ``<unk>``, then sorted words."""
    words = [PAD_TOKEN, UNK_TOKEN] + sorted({t for text in texts for t in tokenize(text)})
    index = {w: i for i, w in enumerate(words)}
    return {"word_list": words, "word2idx_dict": index, "itos": words, "stoi": index, "num_vocab": len(words),
            "UNK_INDEX": index[UNK_TOKEN], "PAD_INDEX": index[PAD_TOKEN]}


def _floats(values) -> list:
    return np.asarray(values, dtype=np.float64).tolist()


def vlnce_episode(record: VLNRecord, number: int, scene_path: str, vocab: dict, max_tokens: int,
                  geodesic_distance: float, turn_deg: float) -> dict:
    """One VLN-CE episode (keys :data:`EPISODE_KEYS`) of a stored VLN record;
    ``geodesic_distance`` is the start→goal shortest path (what VLN-CE's oracle-progress
    sensor divides by), not the reference path's length the record stores."""
    episode = record.episode
    tokens = [vocab["stoi"].get(t, vocab["UNK_INDEX"]) for t in tokenize(record.instruction)]
    if len(tokens) > max_tokens:
        raise InputError(f"{episode.scene_id} vln episode {episode.episode_id}: {len(tokens)} tokens, "
                         f"more than --max-tokens {max_tokens}")
    return {
        "episode_id": number,
        "trajectory_id": number,
        "scene_id": scene_path,
        "start_position": _floats(episode.start_position),
        "start_rotation": _floats(episode.start_rotation),
        "goals": [{"position": _floats(episode.goal_position), "radius": float(episode.goal_radius)}],
        "reference_path": _floats(episode.path),
        "instruction": {"instruction_text": record.instruction,
                        "instruction_tokens": tokens + [vocab["PAD_INDEX"]] * (max_tokens - len(tokens))},
        "info": {
            "geodesic_distance": float(geodesic_distance),
            "reference_path_length": float(episode.geodesic_distance),
            "turn_angle_deg": float(turn_deg),
            "scene": episode.scene_id,
            "episode_index": int(episode.episode_id),
            "level": int(episode.level),
            "subtasks": [{
                "action": s.action, "landmark": s.landmark, "kind": s.kind, "category": s.category,
                "region_id": s.region_id, "object_id": s.object_id, "span": list(s.span),
                "path_start": s.path_start, "path_end": s.path_end,
                "goal_image_position": _floats(s.goal_image_position),
                "goal_image_rotation": _floats(s.goal_image_rotation),
            } for s in record.subtasks],
        },
    }


def expert_locations(record: VLNRecord, navmap, agent) -> np.ndarray:
    """(k + 1, 3) the poses the stored expert actions visit (start first), as the
    simulator replays them with the dataset's agent."""
    episode = record.episode
    yaw = float(quaternion_to_yaw(episode.start_rotation))
    positions, _, _ = replay_actions(navmap, episode.start_position[[0, 2]], yaw, episode.expert_actions, agent)
    return positions


def expert_for_turn(record: VLNRecord, navmap, pathfinder, agent, expert_config, turn_deg: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """(actions, (k + 1, 3) locations) of the expert walking the reference path with turns
    of ``turn_deg``: the stored actions when the dataset's agent turns by that angle, else
    the expert walks the sub-paths again (:func:`a2data.expert.follow_paths`) with that turn."""
    from dataclasses import replace

    from ..expert import follow_paths
    from ..paths import Polyline, polyline_length

    if abs(turn_deg - agent.turn_deg) < 1e-9:
        return np.asarray(record.episode.expert_actions, np.int64), expert_locations(record, navmap, agent)
    episode = record.episode
    paths = []
    for k in range(len(record.subtasks)):
        xz = np.ascontiguousarray(record.subpath(k)[:, [0, 2]], dtype=np.float64)
        paths.append(Polyline(xz, polyline_length(xz)))
    turned = replace(agent, turn_deg=turn_deg)
    start_yaw, goal_yaw = (float(quaternion_to_yaw(q)) for q in (episode.start_rotation, episode.goal_rotation))
    result = None
    for variant in turn_variants(expert_config, agent.turn_deg, turn_deg):
        result = follow_paths(navmap, pathfinder, paths, start_yaw, goal_yaw, turned, variant)
        if result is not None:
            break
    if result is None:
        raise DatasetError(f"{episode.scene_id} vln episode {episode.episode_id}: the expert cannot walk the reference "
                           f"path with {turn_deg:g}° turns within {agent.max_steps} steps")
    return result.actions.astype(np.int64), result.positions


TURN_RETRY_LOOKAHEADS = (0.25, 1.0)
"""Look-aheads (m) tried when the expert at another turn angle gets stuck with the dataset's."""
TURN_RETRY_TOLERANCE = 2.0
"""... and then this multiple of ``goal_tolerance`` (a sub-goal in a corner that the finer
headings cannot reach as closely)."""


def turn_variants(expert_config, dataset_turn_deg: float, turn_deg: float) -> list:
    """Expert settings tried in order to walk a reference path with ``turn_deg`` turns.

    First the dataset's, with as many more detour turns as keep their angle (at 15° two
    turns reach only 30°); then other look-aheads; then a looser goal tolerance. The 30°
    expert of a chain can pass where the 15° one stalls against a door frame or in a
    corner (2 of 200 episodes of ``manifests/val.txt``): each variant is tried only when
    the one before fails."""
    from dataclasses import replace

    turns = math.ceil(expert_config.detour_turns * dataset_turn_deg / turn_deg - 1e-9)
    base = replace(expert_config, detour_turns=max(expert_config.detour_turns, turns))
    variants = [base] + [replace(base, lookahead=a) for a in TURN_RETRY_LOOKAHEADS if a != base.lookahead]
    return variants + [replace(base, goal_tolerance=base.goal_tolerance * TURN_RETRY_TOLERANCE)]


def ground_truth(actions: np.ndarray, locations: np.ndarray, turn_deg: float) -> dict:
    """VLN-CE's ground truth of one episode: the expert's poses and actions (and, beside
    VLN-CE's keys, the turn angle the actions assume)."""
    actions = [int(a) for a in actions]
    return {"locations": _floats(locations), "actions": actions,
            "forward_steps": int(sum(a == MOVE_FORWARD for a in actions)), "turn_angle_deg": float(turn_deg)}


def export_vlnce(config: VLNCEExportConfig, log: Callable[[str], None] = print) -> Path:
    """Write the R2R-Habitat layout of a dataset's VLN episodes; returns the split folder."""
    from ..reader import open_dataset

    layout = DatasetLayout(Path(config.dataset))
    meta = read_meta(layout, scenes_missing_ok=False)
    info = meta.info
    if VLN_ACTION not in info.actions:
        raise InputError(f"dataset at {layout.root} has no vln episodes (build them with "
                         f"`a2data build --action vln`); it holds {', '.join(sorted(info.actions)) or 'none'}")
    split = _split_name(config, info, [VLN_ACTION])
    split_dir = Path(config.out) / split
    _check_split_dir(split_dir, config.overwrite)
    base = Path(config.data_root) if config.data_root is not None else _manifest_folder(info, [VLN_ACTION])
    ok = {r["scene_id"]: r["uri"] for r in meta.scenes if r["action"] == VLN_ACTION and r["status"] == "ok"}
    rows = sorted((r for r in meta.shards if r["action"] == VLN_ACTION and r["scene_id"] in ok),
                  key=lambda r: (r["scene_id"], r["shard_index"]))
    records: list[VLNRecord] = []
    for row in rows:
        problems = verify_shard_against(row, layout)
        if problems:
            raise DatasetError("; ".join(problems))
        records.extend(read_vln_shard(layout.resolve(row["path"])))
    vocab = instruction_vocab([r.instruction for r in records])
    dataset = open_dataset(layout.root)
    from ..expert import ExpertConfig
    from ..paths import PathConfig, PathFinder
    from ..reader import config_from_json

    settings = dataset.settings(VLN_ACTION)
    path_config = config_from_json(PathConfig, settings.get("paths", {}))
    expert_config = config_from_json(ExpertConfig, settings.get("expert", {}))
    with Staging(Path(config.out), layout.root, hint="pass --overwrite to replace it") as staging:
        scene_paths = {s: _scene_path_text(scene_file(parse_uri(ok[s], base=base), config, staging), config.scenes_dir)
                       for s in sorted({r.episode.scene_id for r in records})}
        finders: dict = {}
        episodes, gt = [], {}
        for number, record in enumerate(records, 1):
            episode = record.episode
            key = (episode.scene_id, episode.level)
            navmap = dataset.scene_maps(episode.scene_id).navmap(episode.level)
            if key not in finders:
                finders.clear()  # records come scene by scene
                finders[key] = PathFinder(navmap, path_config)
            geodesic = float(finders[key].geodesic_distance(episode.start_position[[0, 2]],
                                                            episode.goal_position[None, [0, 2]])[0])
            episodes.append(vlnce_episode(record, number, scene_paths[episode.scene_id], vocab, config.max_tokens,
                                          geodesic, config.turn_deg))
            actions, locations = expert_for_turn(record, navmap, finders[key], dataset.agent, expert_config,
                                                 config.turn_deg)
            gt[str(number)] = ground_truth(actions, locations, config.turn_deg)
        staging.write(f"{split}/{split}{JSON_GZ}", json_gz_bytes({"episodes": episodes, "instruction_vocab": vocab}))
        staging.write(f"{split}/{split}_gt{JSON_GZ}", json_gz_bytes(gt))
        # only this export's two files are replaced: anything else in the split folder is the user's
        ours = [split_dir / f"{split}{JSON_GZ}", split_dir / f"{split}_gt{JSON_GZ}"]
        staging.commit(replaceable=ours + _scene_files(Path(config.out)) if config.overwrite else ())
    log(f"a2data export vlnce: {len(episodes)} episodes of {len(scene_paths)} scenes, "
        f"{vocab['num_vocab']} words → {split_dir}")
    return split_dir

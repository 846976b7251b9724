"""``a2train vln-eval``: VLN episodes played by random, goTo-only (ZSON), action-aware (A²Nav) and expert.

Rows: ``random`` (uniform actions under the same m_s / m_e rules), ``goto`` (every
sub-task by the goTo navigator: ZSON's baseline), ``a2nav`` (each sub-task by its
action's navigator, goTo as fallback) and ``expert`` (replays the expert along the
reference path). Sub-tasks come from the episode (``gold``) or from parsing its
instruction (``rules`` / ``llm``). Goals: ``image`` gives each sub-task the goal image
of its gold sub-task (parsed sub-tasks are aligned to the gold ones in order on the
landmark's head noun, :func:`a2train.vln.scoring._lcs_pairs`; an unaligned one takes the
gold sub-task at its relative position), encoded as the navigator was trained
(``clip`` with local CLIP weights, or ``pixels``); ``text`` gives the CLIP text
embedding of the landmark (the paper's zero-shot mode; needs real CLIP weights for
meaningful figures).

Episodes come from a dataset we built (``--episodes``) or from a VLN-CE episode file
(``--vlnce``, :mod:`a2train.vln.vlnce`: R2R-Habitat and RxR-Habitat, scenes resolved
as habitat resolves ``scene_id``). nDTW compares against the ground-truth
``locations``: the expert's poses replayed from the dataset, or the ``_gt.json.gz``
beside the VLN-CE file. The expert row walks the reference path with the expert's
actions; each of its sub-tasks ends where it first comes within the expert's
``goal_tolerance`` of that sub-task's end after the one before ended (the expert walks
the chain sub-path by sub-path, :func:`a2data.expert.follow_paths`), so it succeeds on
every sub-task; its SPL is below 1 because the reference path is longer than the
shortest start–goal path.

A probe navigator (:mod:`a2train.probe`, trained with
``--goal-source pose``) is given the pose of its gold sub-task's goal image camera
instead: the oracle-perception rows, which tell what the sub-task split and the
navigators' actions are worth when seeing is perfect.

Besides sub-task (point) success, each sub-task is scored by its action's region rule
(:mod:`a2train.regions`, with the sub-task's own STOP): ``subtask_region_success``.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from a2data.errors import InputError

from .metrics import SUCCESS_DISTANCE, csr, episode_metrics, mean_interval

GOALS = ("image", "text")
SUBTASK_SOURCES = ("gold", "rules", "llm")
ROWS = ("random", "goto", "a2nav", "expert")
DEFAULT_MAX_SUBTASK_STEPS = 100
"""m_s of our datasets and R2R (the paper's)."""
REPORTED = ("success", "spl", "navigation_error", "oracle_success", "ndtw", "sdtw", "subtask_success", "path_length",
            "steps", "subtask_region_success")
#: Per-sub-task metrics (lists per episode), averaged over all sub-tasks.
PER_SUBTASK = ("subtask_success", "subtask_region_success")


@dataclass(frozen=True)
class VLNEvalConfig:
    """What ``a2train vln-eval`` does; the CLI parses into this."""

    episodes: Path | None = None
    """Dataset holding ``vln`` episodes (``a2data build --action vln``); or give ``vlnce``."""
    vlnce: Path | None = None
    """A VLN-CE episode file (``R2R_VLNCE_v1-3_preprocessed`` or ``RxR_VLNCE_v0`` layout) instead of a dataset."""
    scenes_dir: Path | None = None
    """With ``vlnce``: the folder relative ``scene_id`` resolve against (habitat's ``scenes_dir``)."""
    gt: Path | None = None
    """With ``vlnce``: its ground-truth file; None: ``<file>_gt.json.gz`` beside it."""
    language: str | None = None
    """With an RxR file: only instructions in this language (``en`` matches ``en-US`` and ``en-IN``); None: all."""
    fgr2r: Path | None = None
    """With an R2R file: FG-R2R sub-instructions as the gold sub-tasks (:func:`a2train.vln.vlnce.read_fgr2r`)."""
    navigators: tuple[tuple[str, Path], ...] = ()
    """(action, checkpoint) pairs; a goTo navigator is needed for the goto and a2nav rows."""
    goal: str = "image"
    """``image``: the sub-task's goal image; ``text``: CLIP text embedding of its landmark."""
    subtasks: str = "gold"
    """``gold`` (the episode's), ``rules`` or ``llm`` (parsed from the instruction)."""
    m_s: int | None = None
    """Steps after which the executor moves to the next sub-task; None: the paper's, 50 for an
    RxR file and 100 otherwise (R2R, our datasets)."""
    m_e: int = 500
    """Steps after which the episode ends."""
    rows: tuple[str, ...] = ROWS
    """Which rows to evaluate."""
    split: str | None = None
    """Only this split; None: every vln episode."""
    limit: int | None = None
    """Evaluate the first N episodes (round-robin over scenes); None: all."""
    clip_model: str = "RN50"
    """open_clip model for ``--goal text`` and for image goals of CLIP-trained navigators."""
    clip_weights: Path | None = None
    """Local CLIP weights file; None with ``clip_pretrained='none'`` gives random weights (plumbing only)."""
    clip_pretrained: str | None = None
    """open_clip tag already in the cache, or ``none`` for random weights."""
    goal_source: str | None = None
    """How image goals are encoded (``clip`` / ``pixels``); None: as each checkpoint's run config says."""
    pixel_dim: int = 32
    """Goal width of ``pixels`` goals when the checkpoint does not say."""
    success_distance: float = SUCCESS_DISTANCE
    """Success radius (m) of the final goal (VLN-CE: 3 m)."""
    subtask_success_distance: float = 1.0
    """Radius (m) of per-sub-task success (the navigators' own success distance)."""
    region_entrance_radius: float = 1.5
    """exit / goThrough sub-tasks' region success: the stop lies within this distance (m) of an entrance."""
    llm_url: str | None = None
    """Chat-completions endpoint for ``--subtasks llm``."""
    llm_model: str | None = None
    """Model name for ``--subtasks llm``."""
    deterministic: bool = False
    """Arg-max actions instead of sampling."""
    seed: int = 0
    """Seed of sampled and random actions."""
    device: str = "cpu"
    """torch device of the navigators."""
    progress: bool = True
    """Show a progress bar."""

    def __post_init__(self) -> None:
        if (self.episodes is None) == (self.vlnce is None):
            raise InputError("vln-eval: give either --episodes DATA or --vlnce FILE.json.gz")
        for name in ("episodes", "vlnce", "scenes_dir", "gt", "fgr2r"):
            if getattr(self, name) is not None:
                object.__setattr__(self, name, Path(getattr(self, name)))
        if self.episodes is not None:
            given = [f"--{n.replace('_', '-')}" for n in ("scenes_dir", "gt", "language", "fgr2r") if getattr(self, n)]
            if given:
                raise InputError(f"vln-eval: {', '.join(given)} go with --vlnce, not --episodes")
        if self.goal not in GOALS:
            raise InputError(f"--goal must be one of {', '.join(GOALS)}, got {self.goal!r}")
        if self.subtasks not in SUBTASK_SOURCES:
            raise InputError(f"--subtasks must be one of {', '.join(SUBTASK_SOURCES)}, got {self.subtasks!r}")
        if (self.m_s is not None and self.m_s < 1) or self.m_e < 1:
            raise InputError("--m-s and --m-e must be >= 1")
        bad = [r for r in self.rows if r not in ROWS]
        if bad or not self.rows:
            raise InputError(f"--rows: expected some of {', '.join(ROWS)}, got {', '.join(self.rows) or 'none'}")
        actions = [a for a, _ in self.navigators]
        if len(set(actions)) != len(actions):
            raise InputError(f"--navigator: an action is given twice ({', '.join(actions)})")
        needs = {"goto", "a2nav"} & set(self.rows)
        if needs and "goTo" not in actions:
            raise InputError(f"rows {', '.join(sorted(needs))} need --navigator goTo=CHECKPOINT")
        if self.limit is not None and self.limit < 1:
            raise InputError("--limit must be >= 1")


def parse_navigator(text: str) -> tuple[str, Path]:
    """``"goTo=runs/goTo/ckpt.pt"`` → ("goTo", path); :class:`InputError` otherwise."""
    from .subtask import ACTIONS

    action, sep, path = text.partition("=")
    if not sep or action not in ACTIONS or not path:
        raise InputError(f"--navigator {text!r}: expected ACTION=CHECKPOINT with ACTION one of {', '.join(ACTIONS)}")
    return action, Path(path)


def align_to_gold(parsed: list, gold: list) -> list[int]:
    """For each parsed sub-task, the index of the gold sub-task whose goal it takes."""
    from .scoring import _lcs_pairs
    from .subtask import head_noun

    pairs = dict(_lcs_pairs([head_noun(s.landmark) for s in parsed], [head_noun(s.landmark) for s in gold],
                            lambda a, b: a == b))
    n = max(len(parsed), 1)
    return [pairs.get(i, min(len(gold) - 1, round(i * len(gold) / n))) for i in range(len(parsed))]


LOCATIVE = " in the "
"""Generated landmarks locate furniture by room (``chair in the kitchen``); the object is the landmark."""


def gold_pairs(subtasks) -> list[tuple[str, str]]:
    """(action, landmark) of stored sub-tasks as the parser scores compare them: a room
    locative is dropped (``chair in the kitchen`` names a chair; head nouns match on it)."""
    return [(s.action, s.landmark.split(LOCATIVE)[0]) for s in subtasks]


def parser_scores(records: list, parser: str = "rules"):
    """:func:`a2train.vln.scoring.score` of a parser on the instructions of VLN records."""
    from .parsing import ParseConfig, make_parser
    from .scoring import score

    parse = make_parser(ParseConfig(parser=parser)).parse
    predicted = [[(s.action, s.landmark) for s in parse(r.instruction)] for r in records]
    return score(predicted, [gold_pairs(r.subtasks) for r in records])


def select(records: list, limit: int | None) -> list:
    """The first ``limit`` records in (episode id, scene) order: round-robin over scenes."""
    ordered = sorted(records, key=lambda r: (r.episode.episode_id, r.episode.scene_id))
    return ordered if limit is None else ordered[:limit]


SUBTASK_TYPES = (("goTo", "object"), ("goPast", "object"), ("goInto", "region"), ("goThrough", "region"),
                 ("exit", "region"))
"""The paper's sub-task types (§3.2), in its Table 5's column order."""


def subtask_type(action: str, kind: str) -> str:
    """``"goTo/object"``: a sub-task type as the per-episode results name it."""
    return f"{action}/{kind}"


def summarise(per_episode: list[dict]) -> dict:
    """Means and 95 % half-widths of the reported metrics over episodes, sub-task SR and
    sub-task region SR per sub-task type (``subtask_type_success``,
    ``subtask_type_region_success``: type → mean, half-width, count; the region one only
    where episodes judge regions), and the mean ratio of path length to shortest path."""
    out: dict = {"episodes": len(per_episode)}
    for name in REPORTED:
        if name in PER_SUBTASK:
            values = [v for e in per_episode for v in e.get(name, ())]
        else:
            values = [e[name] for e in per_episode]
        mean, half = mean_interval(values)
        out[name], out[name + "_ci95"] = mean, half
    for key, name in (("subtask_type_success", "subtask_success"),
                      ("subtask_type_region_success", "subtask_region_success")):
        by_type: dict = {}
        for e in per_episode:
            for value, kind in zip(e.get(name, ()), e.get("subtask_types", [])):
                by_type.setdefault(kind, []).append(value)
        if by_type or key == "subtask_type_success":
            out[key] = {k: [*mean_interval(v), len(v)] for k, v in sorted(by_type.items())}
    ratios = [e["path_length"] / e["shortest"] for e in per_episode if e.get("shortest", 0) > 0]
    out["path_over_shortest"] = float(np.mean(ratios)) if ratios else math.nan
    return out


CI_LEGEND = "± : half-width of the normal 95 % interval over episodes (over sub-tasks for sub-task SR)"


def csr_line(name: str, value: float) -> str:
    """``CSR(a, b) = 0.722``, or why it is nan."""
    if math.isnan(value):
        return f"CSR({name}) = nan (both success rates are 0: the consistency is undefined)"
    return f"CSR({name}) = {value:.3f}"


def trained_clip_weights(ckpt) -> tuple[Path | None, str | None] | None:
    """``(weights file, pretrained tag)`` of the CLIP that embedded a navigator's training goals,
    read from its training dataset's ``embeddings/<model>/info.json`` when that dataset is
    here: random weights give ``(None, "none")``, so a navigator trained on them needs no
    ``--clip-pretrained none`` again; None when it cannot be told (then the flags decide)."""
    from a2data.embed import RANDOM_WEIGHTS, embedding_info

    config = ckpt.config if isinstance(ckpt.config, dict) else {}
    data, clip_model = config.get("data"), ckpt.goal.get("clip_model")
    if not isinstance(data, str):
        return None
    try:
        meta = embedding_info(data, clip_model).get("weights_meta", {})
    except InputError:
        return None
    if meta.get("source") == "random":
        return None, RANDOM_WEIGHTS
    if meta.get("source") == "tag" and isinstance(meta.get("tag"), str):
        return None, meta["tag"]
    if meta.get("source") == "file" and isinstance(meta.get("path"), str) and Path(meta["path"]).is_file():
        return Path(meta["path"]), None
    return None


def format_table(report: dict) -> str:
    """The rows as an aligned text table (mean ± 95 % half-width), with its legend."""
    columns = ("success", "spl", "navigation_error", "oracle_success", "ndtw", "sdtw", "subtask_success",
               "subtask_region_success")
    heads = ("SR", "SPL", "NE (m)", "OSR", "nDTW", "SDTW", "sub-task SR", "sub-task regSR")
    lines = [f"{'row':<8} {'n':>4} " + " ".join(f"{h:>14}" for h in heads)]
    for row, summary in report["rows"].items():
        # a report saved before a metric existed shows '–' there
        cells = [f"{summary[c]:.3f}±{summary[c + '_ci95']:.3f}" if c in summary else "–" for c in columns]
        lines.append(f"{row:<8} {summary['episodes']:>4} " + " ".join(f"{c:>14}" for c in cells))
    lines.append(CI_LEGEND)
    expert = report["rows"].get("expert")
    if expert is not None and expert["spl"] < 1:
        lines.append(f"expert SPL < 1: it walks the reference path, on average {expert['path_over_shortest']:.2f}× "
                     f"as long as the shortest start–goal path")
    if "csr_a2nav_goto" in report:
        lines.append(csr_line("a2nav, goto", report["csr_a2nav_goto"]))
    return "\n".join(lines)


def format_subtask_table(report: dict) -> str:
    """SR per sub-task type as the paper's Table 5: rows the navigators (report rows),
    columns (goTo, object) … (exit, region); ``mean±half-width (n sub-tasks)``, ``—`` where
    the row ran no sub-task of that type."""
    heads = [f"({a}, {k})" for a, k in SUBTASK_TYPES]
    width = 22
    lines = ["sub-task SR per type", f"{'row':<8} " + " ".join(f"{h:>{width}}" for h in heads)]
    for row, summary in report["rows"].items():
        cells = []
        for action, kind in SUBTASK_TYPES:
            found = summary.get("subtask_type_success", {}).get(subtask_type(action, kind))
            if found is None:
                cells.append("—")
            else:
                mean, half, n = found
                cells.append(f"{mean:.3f}±{half:.3f} ({n})")
        lines.append(f"{row:<8} " + " ".join(f"{c:>{width}}" for c in cells))
    lines.append(CI_LEGEND.replace("over episodes (over sub-tasks for sub-task SR)", "over the type's sub-tasks"))
    return "\n".join(lines)


def expert_subtask_ends(positions: np.ndarray, subgoals: np.ndarray, tolerance: float) -> np.ndarray:
    """(k,) pose index where each sub-task of an expert walk ends: the first pose after the
    previous sub-task's end within ``tolerance`` (x-z) of this one's end, else its closest
    approach after the previous end; the last sub-task ends with the walk.

    positions : (T + 1, 3); subgoals : (k, 3).

    >>> p = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 0, 0], [1, 0, 1]], float)
    >>> expert_subtask_ends(p, np.array([[1, 0, 0], [2, 0, 0], [1, 0, 1]], float), 0.2).tolist()
    [1, 2, 4]
    """
    xz = np.asarray(positions, np.float64)[:, [0, 2]]
    ends, start = [], 0
    for goal in np.asarray(subgoals, np.float64)[:, [0, 2]]:
        distance = np.linalg.norm(xz[start:] - goal, axis=1)
        within = np.flatnonzero(distance <= tolerance)
        start += int(within[0]) if len(within) else int(np.argmin(distance))
        ends.append(start)
    if ends:
        ends[-1] = len(xz) - 1
    return np.asarray(ends, dtype=np.int64)


@dataclass
class _Scene:
    navmaps: dict
    pathfinders: dict
    renderer: object


@dataclass
class VLNEvaluator:
    """Plays VLN episodes of a dataset or a VLN-CE file (see the module docstring)."""

    config: VLNEvalConfig
    _scenes: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        from a2data.agent import AgentConfig
        from a2data.expert import ExpertConfig
        from a2data.reader import config_from_json

        if self.config.vlnce is not None:
            from .vlnce import default_max_subtask_steps, read_benchmark

            self.dataset = None
            self.benchmark = read_benchmark(self.config.vlnce, self.config.scenes_dir, self.config.gt,
                                            self.config.language, self.config.fgr2r)
            self.agent = AgentConfig()
            self.expert_config = ExpertConfig()
            self.m_s = self.config.m_s or default_max_subtask_steps(self.benchmark.layout)
            records = list(self.benchmark.records)
            if self.config.subtasks == "gold":
                bare = [r for r in records if not r.subtasks]
                if bare:
                    raise InputError(f"{self.config.vlnce}: {len(bare)} episodes (episode_id {bare[0].episode.episode_id}"
                                     f"{', ...' if len(bare) > 1 else ''}) carry no gold sub-tasks: pass --fgr2r FILE "
                                     f"(R2R) or --subtasks rules")
        else:
            from a2data.reader import open_dataset
            from a2data.vln.record import vln_records

            self.benchmark = None
            self.dataset = open_dataset(self.config.episodes)
            if "vln" not in self.dataset.actions:
                raise InputError(f"{self.config.episodes}: no vln episodes (build them with `a2data build --action vln`)")
            selection = self.dataset.filter(action="vln", split=self.config.split)
            records = vln_records(selection)
            self.agent = self.dataset.agent
            self.expert_config = config_from_json(ExpertConfig, self.dataset.settings("vln").get("expert", {}))
            self.m_s = self.config.m_s or DEFAULT_MAX_SUBTASK_STEPS
        self.records = select(records, self.config.limit)
        self._trained_clip: tuple[Path | None, str | None] | None = None
        self.policies = self._load_navigators()
        if self.benchmark is not None and self.config.goal == "image" and ({"goto", "a2nav"} & set(self.config.rows)):
            raise InputError(f"{self.config.vlnce}: VLN-CE episodes carry no goal images; use --goal text "
                             f"(CLIP text of each landmark, the paper's zero-shot setting)")
        sizes = {p.cfg.image_size for p, _ in self.policies.values() if p.cfg.image_size is not None}  # probes see none
        if len(sizes) > 1:
            raise InputError(f"--navigator: the checkpoints see images of different sizes {sorted(sizes)}")
        self.image_size = sizes.pop() if sizes else 32
        self._clip = None
        self._text = None
        self._text_vectors: dict = {}

    # -- navigators and goals -----------------------------------------------------------
    def _load_navigators(self) -> dict:
        from a2train.checkpoint import load_policy

        out = {}
        for action, path in self.config.navigators:
            policy, ckpt = load_policy(path, map_location=self.config.device)
            policy.to(self.config.device).eval()
            goal = ckpt.goal
            source = ckpt.goal_source(self.config.goal_source)
            if source not in ("clip", "pixels", "learned", "pose"):
                raise InputError(f"--navigator {action}={path}: unknown goal source {source!r} "
                                 f"(clip, pixels, learned or pose)")
            if (source == "pose") != hasattr(policy.cfg, "view"):
                raise InputError(f"--navigator {action}={path}: goal source 'pose' is for probe navigators, and a "
                                 f"probe navigator takes only that (got {source!r})")
            if source == "pose" and self.config.goal == "text":
                raise InputError(f"--navigator {action}={path}: a probe navigator takes its sub-task's goal pose "
                                 f"(oracle perception), not CLIP text goals: use --goal image")
            if source == "learned" and self.config.goal == "text":
                raise InputError(f"--navigator {action}={path}: the navigator encodes goal images itself "
                                 f"(--goal-source learned), so it cannot take CLIP text goals: use --goal image")
            out[action] = (policy, {"source": source, "pixel_dim": int(goal.get("pixel_dim", self.config.pixel_dim))})
            if source == "clip" and self._trained_clip is None:
                self._trained_clip = trained_clip_weights(ckpt)
        return out

    def _clip_model(self):
        if self._clip is None:
            from a2data.embed import load_clip

            self._clip = load_clip(self.config.clip_model, *self._clip_weights())
        return self._clip

    def _clip_weights(self) -> tuple[Path | None, str | None]:
        """(weights file, pretrained tag): the flags', else the CLIP the navigators' goals were embedded with."""
        weights, pretrained = self.config.clip_weights, self.config.clip_pretrained
        if weights is None and pretrained is None and self._trained_clip is not None:
            return self._trained_clip
        return weights, pretrained

    def goal_vector(self, action_source: dict, subtask, gold_subtask) -> np.ndarray:
        """The goal observation of one sub-task for a navigator trained with ``action_source``:
        an L2-normalised (D,) embedding, or the (H, W, 3) uint8 goal image for a navigator
        that encodes goal images itself (``learned``)."""
        if self.config.goal == "text":
            if self._text is None:
                from .actionmap import ClipTextEmbedder

                self._text = ClipTextEmbedder(self.config.clip_model, *self._clip_weights())
            if subtask.landmark not in self._text_vectors:  # landmarks repeat across episodes and rows
                self._text_vectors[subtask.landmark] = self._text.embed([subtask.landmark])[0]
            vector = self._text_vectors[subtask.landmark]
        elif action_source["source"] == "pose":  # oracle perception: where the goal image was taken
            from a2data.agent import quaternion_to_yaw

            if gold_subtask is None:  # a parsed sub-task beyond the gold ones: no pose to give
                return np.zeros(3, np.float32)

            position = gold_subtask.goal_image_position
            return np.array([position[0], position[2], quaternion_to_yaw(gold_subtask.goal_image_rotation)], np.float32)
        elif action_source["source"] == "learned":  # the goal image itself, at the view's size
            from a2data.images import decode_png
            from a2train.env import goal_image_observation

            return goal_image_observation(decode_png(gold_subtask.goal_image), (self.image_size, self.image_size))
        elif action_source["source"] == "pixels":
            from a2data.images import decode_png
            from a2train.env import pixel_goal_embedding

            vector = pixel_goal_embedding(decode_png(gold_subtask.goal_image)[None], action_source["pixel_dim"])[0]
        else:
            from a2data.embed import encode_images

            model, preprocess, _ = self._clip_model()
            vector = encode_images(model, preprocess, [gold_subtask.goal_image])[0]
        vector = np.asarray(vector, np.float32)
        return vector / max(float(np.linalg.norm(vector)), 1e-12)

    def subtasks_of(self, record) -> tuple[list, list[int]]:
        """(sub-tasks to run, index of the gold sub-task each takes its goal from)."""
        from .subtask import SubTask

        gold = [SubTask(s.action, s.landmark, s.kind, s.span) for s in record.subtasks]
        if self.config.subtasks == "gold":
            return gold, list(range(len(gold)))
        if self.config.subtasks == "rules":
            from .rules import parse_rules

            parsed = parse_rules(record.instruction)
        else:
            from .llm import LLMConfig, LLMParser

            if getattr(self, "_llm", None) is None:
                llm = {k: v for k, v in (("url", self.config.llm_url), ("model", self.config.llm_model)) if v}
                self._llm = LLMParser(LLMConfig(**llm))
            parsed = self._llm.parse(record.instruction)
        return parsed, align_to_gold(parsed, gold) if parsed and gold else []

    # -- scenes -------------------------------------------------------------------------
    def scene(self, scene_id: str) -> _Scene:
        if scene_id not in self._scenes:
            from dataclasses import replace

            from a2data.paths import PathConfig, PathFinder
            from a2data.reader import config_from_json
            from a2data.render import RenderConfig, Renderer

            self._scenes.clear()  # one scene at a time: records are grouped by scene
            agent = replace(self.agent, image_width=self.image_size, image_height=self.image_size)
            if self.dataset is not None:
                maps = self.dataset.scene_maps(scene_id)
                scene, navmaps = maps.scene, maps.navmaps
                settings = self.dataset.settings("vln")
                render_config = config_from_json(RenderConfig, settings.get("render", {}))
                path_config = config_from_json(PathConfig, settings.get("paths", {}))
            else:
                scene, navmaps = self.benchmark.scene_maps(scene_id, self.agent)
                render_config, path_config = RenderConfig(), PathConfig()
            renderer = Renderer(scene, agent, render_config)
            self._scenes[scene_id] = _Scene({m.level: m for m in navmaps},
                                            {m.level: PathFinder(m, path_config) for m in navmaps}, renderer)
        return self._scenes[scene_id]

    def level_of(self, record) -> int:
        """The navigable map an episode plays on: the record's level, or (VLN-CE episodes
        name none) the floor nearest the start's height."""
        if record.episode.level is not None:
            return int(record.episode.level)
        navmaps = self.scene(record.episode.scene_id).navmaps
        y = float(record.episode.start_position[1])
        return min(navmaps, key=lambda level: abs(navmaps[level].floor_y - y))

    def reference(self, record) -> np.ndarray:
        """(n, 3) the ground-truth locations nDTW compares against: the expert's poses."""
        if self.dataset is None:
            return record.gt_locations
        from a2data.vln.vlnce import expert_locations

        return expert_locations(record, self.scene(record.episode.scene_id).navmaps[record.episode.level], self.agent)

    # -- one episode --------------------------------------------------------------------
    def play(self, record, row: str, seed: int):
        """One episode played by ``row`` → (:class:`~a2train.vln.executor.Trajectory`, sub-tasks run,
        index of the gold sub-task of each)."""
        from a2data.agent import quaternion_to_yaw
        from a2data.sim import Simulator

        from .executor import END_STOP, ActionAwareAgent, PolicyNavigator, ProbeNavigator, RandomNavigator, Trajectory

        episode = record.episode
        scene = self.scene(episode.scene_id)
        level = self.level_of(record)
        navmap, pathfinder = scene.navmaps[level], scene.pathfinders[level]
        start_yaw = float(quaternion_to_yaw(episode.start_rotation))
        if row == "expert":  # the expert's walk of the reference path (the ground-truth locations)
            positions = np.asarray(self.reference(record), np.float64)
            subgoals = np.array([s.goal_position for s in record.subtasks]).reshape(-1, 3)
            ends = expert_subtask_ends(positions, subgoals, self.expert_config.goal_tolerance)
            if not len(ends):
                ends = np.array([len(positions) - 1])
            steps = np.searchsorted(ends, np.arange(1, len(positions)), side="left")
            yaws = [start_yaw] * len(positions)
            if self.dataset is not None:
                from a2data.sim import replay_actions

                _, yaws, _ = replay_actions(navmap, episode.start_position[[0, 2]], start_yaw, episode.expert_actions,
                                            self.agent)
            trajectory = Trajectory(list(positions), list(yaws), [int(a) for a in episode.expert_actions],
                                    [int(k) for k in steps], [(int(e), END_STOP) for e in ends], True)
            return trajectory, list(record.subtasks), list(range(len(record.subtasks)))
        subtasks, gold_index = self.subtasks_of(record)
        chosen = {} if row == "random" else self.policies if row == "a2nav" else {"goTo": self.policies["goTo"]}
        seeing = any(s["source"] != "pose" for _, s in chosen.values())  # else nothing needs rendering
        sim = Simulator(navmap, self.agent, scene.renderer if seeing else None, pathfinder)
        if row == "random":
            navigators = {"goTo": RandomNavigator(seed)}
        else:
            navigators = {a: ProbeNavigator(p, sim, self.config.device, self.config.deterministic, seed)
                          if s["source"] == "pose" else PolicyNavigator(p, self.config.device, self.config.deterministic, seed)
                          for a, (p, s) in chosen.items()}
        agent = ActionAwareAgent(navigators, "goTo", self.m_s, self.config.m_e)
        sources = {a: s for a, (_, s) in self.policies.items()}
        goals = []
        for k, subtask in enumerate(subtasks):
            gold = record.subtasks[gold_index[k]] if k < len(gold_index) else None
            source = sources.get(subtask.action if row == "a2nav" else "goTo", sources.get("goTo"))
            goals.append(self.goal_vector(source, subtask, gold) if source else np.zeros(1, np.float32))
        trajectory = agent.run(sim, episode.start_position, start_yaw, [s.action for s in subtasks], goals)
        return trajectory, subtasks, gold_index

    def run_episode(self, record, row: str, seed: int) -> dict:
        """The metrics of one episode played by ``row``."""
        from a2data.errors import DatasetError

        episode = record.episode
        key = [episode.scene_id, int(episode.episode_id)]
        pathfinder = self.scene(episode.scene_id).pathfinders[self.level_of(record)]
        trajectory, subtasks, gold_index = self.play(record, row, seed)
        goal_xz = episode.goal_position[[0, 2]]
        positions = np.asarray(trajectory.positions, np.float64)
        xz = positions[:, [0, 2]]
        scored = [(k, e) for k, (e, _) in enumerate(trajectory.ends) if k < len(gold_index)]
        end_distances = [float(np.linalg.norm(xz[e] - record.subtasks[gold_index[k]].goal_position[[0, 2]]))
                         for k, e in scored]
        along = pathfinder.geodesic_distance(goal_xz, xz)  # geodesic distance is symmetric: one query
        shortest = float(pathfinder.geodesic_distance(episode.start_position[[0, 2]], goal_xz[None])[0])
        try:
            metrics = episode_metrics(positions, along, trajectory.stopped, shortest, self.reference(record),
                                      end_distances, len(gold_index), self.config.success_distance,
                                      self.config.subtask_success_distance)
        except ValueError as e:
            raise DatasetError(f"{self.config.vlnce or self.config.episodes}: episode {key[0]}/{key[1]}: {e}") from None
        types = [subtask_type(record.subtasks[g].action, record.subtasks[g].kind) for g in gold_index]
        regions = self.subtask_region_success(record, trajectory, subtasks, gold_index) if self.dataset is not None else []
        return {"key": key, **metrics.as_dict(), "shortest": shortest, "subtask_types": types,
                "subtask_region_success": regions}

    def subtask_region_success(self, record, trajectory, subtasks, gold_index) -> list[float]:
        """Per sub-task (of the gold sub-tasks' count), whether the agent met its action's region rule
        (:mod:`a2train.regions`) over the steps the sub-task ran, ending with its own STOP; goTo and
        sub-tasks never started count their point success and failure. The rule's region and landmark
        are those of the gold sub-task it took its goal from. Episodes of a dataset only: a VLN-CE
        file holds no sub-task paths or regions to judge them by (its rows report nan)."""
        from a2train.regions import RegionConfig, region_success, region_task

        from .executor import END_STOP

        episode = record.episode
        maps = self.dataset.scene_maps(episode.scene_id)
        navmap = next(m for m in maps.navmaps if m.level == episode.level)
        xz = np.asarray(trajectory.positions)[:, [0, 2]]
        out, start = [], 0
        for k, (end, why) in enumerate(trajectory.ends[:len(record.subtasks)]):
            gold = record.subtasks[gold_index[k]] if k < len(gold_index) else record.subtasks[-1]
            action = subtasks[k].action if k < len(subtasks) else gold.action
            regionless = action in ("goInto", "goThrough", "exit") and gold.region_id < 0  # a parsed action on an object
            task = None if regionless else region_task(
                action, gold.region_id, episode.level, gold.goal_image_position[[0, 2]],
                episode.path[gold.path_start:gold.path_end + 1, [0, 2]], maps.scene, navmap, lambda: maps.entrances,
                RegionConfig(entrance_radius=self.config.region_entrance_radius))
            if task is None:
                point = float(np.linalg.norm(xz[end] - gold.goal_position[[0, 2]])) <= self.config.subtask_success_distance
                out.append(float(point))
            else:
                out.append(float(region_success(task, xz[start:end + 1], why == END_STOP)))
            start = end
        return out + [0.0] * (len(record.subtasks) - len(out))

    def evaluate(self) -> dict:
        from tqdm import tqdm

        rows = {}
        total = len(self.records) * len(self.config.rows)
        bar = tqdm(total=total, desc="vln-eval", unit="ep", disable=not self.config.progress)
        per_row = {}
        # played scene by scene (one renderer and path finders per scene and row), reported in
        # record order; each episode's seed follows its record, so the order changes nothing else
        play_order = sorted(range(len(self.records)), key=lambda i: self.records[i].episode.scene_id)
        for row in self.config.rows:
            episodes: list = [None] * len(self.records)
            for i in play_order:
                episodes[i] = self.run_episode(self.records[i], row, self.config.seed + i)
                bar.update(1)
            per_row[row] = episodes
            rows[row] = summarise(episodes)
        bar.close()
        source = {"vlnce": str(self.config.vlnce), "layout": self.benchmark.layout} if self.benchmark else {
            "episodes": str(self.config.episodes)}
        report = {"config": {**source, "goal": self.config.goal,
                             "subtasks": self.config.subtasks, "m_s": self.m_s, "m_e": self.config.m_e,
                             "navigators": {a: str(p) for a, p in self.config.navigators}},
                  "rows": rows, "per_episode": per_row}
        if "a2nav" in rows and "goto" in rows:
            report["csr_a2nav_goto"] = csr(rows["a2nav"]["success"], rows["goto"]["success"])
        return report


def vln_eval(config: VLNEvalConfig) -> dict:
    """The report of ``a2train vln-eval`` (rows, per-episode metrics)."""
    return VLNEvaluator(config).evaluate()


def report_json(report: dict) -> str:
    return json.dumps(report, indent=2, default=float)


def read_report(path) -> dict:
    """A report written by ``vln-eval --save`` (or printed by ``--json``); InputError naming the file."""
    path = Path(path)
    try:
        report = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise InputError(f"{path}: cannot read a vln-eval report: {e}") from None
    rows = report.get("rows") if isinstance(report, dict) else None
    if not isinstance(rows, dict) or not all(isinstance(r, dict) and isinstance(r.get("success"), (int, float))
                                             for r in rows.values()):
        raise InputError(f"{path}: expected a vln-eval report ({{\"rows\": {{row: {{\"success\": SR, ...}}}}}}, "
                         f"as `a2train vln-eval --save` writes)")
    return report


def csr_table(a: dict, b: dict, names: tuple[str, str] = ("A", "B")) -> str:
    """CSR per row present in both reports (the paper's Table 1 column)."""
    common = [r for r in a["rows"] if r in b["rows"]]
    if not common:
        raise InputError(f"the two reports share no row ({', '.join(a['rows'])} vs {', '.join(b['rows'])})")
    lines = [f"{'row':<8} {'SR ' + names[0]:>10} {'SR ' + names[1]:>10} {'CSR':>8}"]
    for row in common:
        sa, sb = a["rows"][row]["success"], b["rows"][row]["success"]
        value = csr(sa, sb)
        lines.append(f"{row:<8} {sa:>10.3f} {sb:>10.3f} {'nan' if math.isnan(value) else f'{value:.3f}':>8}")
    lines.append("CSR = 1 − |SR_A − SR_B| / max(SR_A, SR_B); nan where both success rates are 0 (undefined)")
    return "\n".join(lines)

"""How a VLN episode is stored: an episode row plus the instruction and its sub-tasks.

A VLN shard holds every column of :data:`a2data.shards.EPISODE_SCHEMA` (the whole
chain as one episode: start, final goal, the reference ``path``, the expert over it,
the last sub-task's goal image) followed by :data:`VLN_FIELDS`, one list entry per
sub-task. Shards of the other actions are untouched: readers of episodes read VLN
shards too (extra columns are ignored), and :func:`read_vln_shard` reads the rest.

Sub-task ``k`` spans ``path[path_start:path_end + 1]``; ``path_start`` of one sub-task
is ``path_end`` of the one before, so sub-paths join end to end.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Sequence

import numpy as np
import pyarrow as pa

from ..arrow import arrow_array
from ..errors import DatasetError
from ..shards import (
    EPISODE_SCHEMA,
    HF_METADATA_KEY,
    POSITION,
    ROTATION,
    EpisodeRecord,
    ShardInfo,
    iter_records,
    read_table,
    records_to_table,
    write_episode_table,
)

KINDS = ("object", "region")

VLN_FIELDS = [
    pa.field("instruction", pa.string()),
    pa.field("subtask_actions", pa.list_(pa.string())),
    pa.field("subtask_landmarks", pa.list_(pa.string())),
    pa.field("subtask_kinds", pa.list_(pa.string())),
    pa.field("subtask_categories", pa.list_(pa.string())),
    pa.field("subtask_region_ids", pa.list_(pa.int32())),
    pa.field("subtask_object_ids", pa.list_(pa.int32())),
    pa.field("subtask_path_starts", pa.list_(pa.int32())),
    pa.field("subtask_path_ends", pa.list_(pa.int32())),
    pa.field("subtask_spans", pa.list_(pa.list_(pa.int32(), 2))),
    pa.field("subtask_goal_positions", pa.list_(POSITION)),
    pa.field("subtask_goal_image_positions", pa.list_(POSITION)),
    pa.field("subtask_goal_image_rotations", pa.list_(ROTATION)),
    pa.field("subtask_goal_images", pa.list_(pa.binary())),
]
"""The VLN columns after the episode columns (one list entry per sub-task)."""


def _vln_schema() -> pa.Schema:
    meta = dict(EPISODE_SCHEMA.metadata)
    hf = json.loads(meta[HF_METADATA_KEY])
    features = hf["info"]["features"]
    for f in VLN_FIELDS:
        inner = f.type.value_type if pa.types.is_list(f.type) else f.type
        if f.name == "instruction":
            features[f.name] = {"_type": "Value", "dtype": "string"}
        elif f.name == "subtask_goal_images":
            features[f.name] = {"_type": "Sequence", "feature": {"_type": "Image"}}
        elif pa.types.is_fixed_size_list(inner):
            features[f.name] = {"_type": "Sequence", "feature": {
                "_type": "Sequence", "feature": {"_type": "Value", "dtype": str(inner.value_type).replace("double", "float64")},
                "length": inner.list_size}}
        else:
            features[f.name] = {"_type": "Sequence", "feature": {"_type": "Value", "dtype": str(inner)}}
    meta[HF_METADATA_KEY] = json.dumps(hf).encode()
    return pa.schema(list(EPISODE_SCHEMA) + VLN_FIELDS, metadata=meta)


VLN_SCHEMA = _vln_schema()
"""Every column of a VLN shard."""


@dataclass(frozen=True)
class VLNSubTask:
    """One stored sub-task of a VLN episode."""

    action: str
    """goTo, goPast, goInto, goThrough or exit."""
    landmark: str
    """As the instruction names it, lower case, attributes kept (``large table``, ``kitchen``)."""
    kind: str
    """``object`` (furniture) or ``region`` (a room)."""
    category: str
    """The object's category or the region's label, without attributes."""
    region_id: int
    """The region of a region sub-task, -1 for objects."""
    object_id: int
    """The scene object of an object sub-task, -1 for regions."""
    path_start: int
    """Index of the sub-path's first point in the episode's reference path."""
    path_end: int
    """Index of its last point (the next sub-task's ``path_start``)."""
    goal_position: np.ndarray
    """(3,) the sub-path's end."""
    goal_image_position: np.ndarray
    """(3,) where the sub-task's goal image is taken (by its action's rule)."""
    goal_image_rotation: np.ndarray
    """(4,) quaternion [x, y, z, w] of the goal image."""
    goal_image: bytes
    """PNG."""
    span: tuple[int, int]
    """``[start, end)`` characters of the instruction that describe this sub-task."""

    def __post_init__(self) -> None:
        problems = []
        if self.kind not in KINDS:
            problems.append(f"kind {self.kind!r} not in {KINDS}")
        if not 0 <= self.path_start < self.path_end:
            problems.append(f"path span {self.path_start}..{self.path_end} is not increasing")
        if problems:
            raise ValueError("VLNSubTask: " + "; ".join(problems))
        for name, size in (("goal_position", 3), ("goal_image_position", 3), ("goal_image_rotation", 4)):
            value = np.asarray(getattr(self, name), dtype=np.float64).reshape(size).copy()
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "span", (int(self.span[0]), int(self.span[1])))

    def with_span(self, span: tuple[int, int]) -> VLNSubTask:
        return replace(self, span=span)

    def as_pair(self) -> tuple[str, str]:
        """``(action, landmark)`` as the parser scores compare them."""
        return self.action, self.landmark


@dataclass(frozen=True, eq=False)
class VLNRecord:
    """A stored VLN episode: the chain as one episode, its instruction and sub-tasks."""

    episode: EpisodeRecord
    instruction: str
    subtasks: tuple[VLNSubTask, ...]

    def __post_init__(self) -> None:
        n = len(self.episode.path)
        problems = []
        if not self.subtasks:
            problems.append("no sub-tasks")
        else:
            if self.subtasks[0].path_start != 0 or self.subtasks[-1].path_end != n - 1:
                problems.append(f"sub-task spans {self.subtasks[0].path_start}..{self.subtasks[-1].path_end} "
                                f"do not cover the path's {n} points")
            for k in range(1, len(self.subtasks)):
                if self.subtasks[k].path_start != self.subtasks[k - 1].path_end:
                    problems.append(f"sub-task {k} starts at point {self.subtasks[k].path_start}, "
                                    f"the one before ends at {self.subtasks[k - 1].path_end}")
        for k, s in enumerate(self.subtasks):
            if not 0 <= s.span[0] <= s.span[1] <= len(self.instruction):
                problems.append(f"sub-task {k} span {s.span} outside the instruction")
        if problems:
            raise ValueError(f"invalid VLNRecord (scene {self.episode.scene_id!r}, episode "
                             f"{self.episode.episode_id}): " + "; ".join(problems))

    def subpath(self, k: int) -> np.ndarray:
        """(m, 3) points of sub-task ``k``'s span of the reference path."""
        s = self.subtasks[k]
        return self.episode.path[s.path_start:s.path_end + 1]


def vln_table(records: Sequence[VLNRecord]) -> pa.Table:
    """Arrow table of :data:`VLN_SCHEMA`, one row per record."""
    base = records_to_table([r.episode for r in records])
    def lists(fn, arrow_type):
        return arrow_array([[fn(s) for s in r.subtasks] for r in records], arrow_type)
    vectors = lambda name: lambda s: getattr(s, name).tolist()  # noqa: E731
    extra = [
        arrow_array([r.instruction for r in records], pa.string()),
        lists(lambda s: s.action, VLN_FIELDS[1].type),
        lists(lambda s: s.landmark, VLN_FIELDS[2].type),
        lists(lambda s: s.kind, VLN_FIELDS[3].type),
        lists(lambda s: s.category, VLN_FIELDS[4].type),
        lists(lambda s: s.region_id, VLN_FIELDS[5].type),
        lists(lambda s: s.object_id, VLN_FIELDS[6].type),
        lists(lambda s: s.path_start, VLN_FIELDS[7].type),
        lists(lambda s: s.path_end, VLN_FIELDS[8].type),
        lists(lambda s: list(s.span), VLN_FIELDS[9].type),
        lists(vectors("goal_position"), VLN_FIELDS[10].type),
        lists(vectors("goal_image_position"), VLN_FIELDS[11].type),
        lists(vectors("goal_image_rotation"), VLN_FIELDS[12].type),
        lists(lambda s: s.goal_image, VLN_FIELDS[13].type),
    ]
    return pa.Table.from_arrays(list(base.columns) + extra, schema=VLN_SCHEMA)


def write_vln_shard(path: Path | str, records: Sequence[VLNRecord]) -> ShardInfo:
    """Write VLN ``records`` atomically (same records → same bytes)."""
    return write_episode_table(path, vln_table(records), [r.episode.episode_id for r in records])


def records_from_table(table: pa.Table) -> list[VLNRecord]:
    """The VLN records of a table of :data:`VLN_SCHEMA` (e.g. one read by :func:`read_vln_shard`)."""
    episodes = list(iter_records(table))
    columns = {f.name: table.column(f.name).to_pylist() for f in VLN_FIELDS}
    out = []
    for i, episode in enumerate(episodes):
        subtasks = tuple(
            VLNSubTask(
                action=columns["subtask_actions"][i][k], landmark=columns["subtask_landmarks"][i][k],
                kind=columns["subtask_kinds"][i][k], category=columns["subtask_categories"][i][k],
                region_id=columns["subtask_region_ids"][i][k], object_id=columns["subtask_object_ids"][i][k],
                path_start=columns["subtask_path_starts"][i][k], path_end=columns["subtask_path_ends"][i][k],
                goal_position=columns["subtask_goal_positions"][i][k],
                goal_image_position=columns["subtask_goal_image_positions"][i][k],
                goal_image_rotation=columns["subtask_goal_image_rotations"][i][k],
                goal_image=columns["subtask_goal_images"][i][k], span=tuple(columns["subtask_spans"][i][k]),
            )
            for k in range(len(columns["subtask_actions"][i]))
        )
        out.append(VLNRecord(episode, columns["instruction"][i], subtasks))
    return out


def read_vln_shard(path: Path | str) -> list[VLNRecord]:
    """All VLN records of one shard; :class:`DatasetError` naming the file on a bad one."""
    path = Path(path)
    table = read_table(path, VLN_SCHEMA, "episodes")
    try:
        return records_from_table(table)
    except (ValueError, TypeError, IndexError) as e:
        raise DatasetError(f"{path}: {e}") from None


def vln_records(dataset) -> list[VLNRecord]:
    """Every VLN record of an :class:`a2data.reader.Dataset` (its ``vln`` shards), in shard order."""
    out: list[VLNRecord] = []
    for path in dataset.filter(action="vln").shard_paths:
        out.extend(read_vln_shard(path))
    return out

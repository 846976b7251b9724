"""The bounds of a build's settings and the check of the settings an ``info.json`` records:
below both :mod:`a2data.build`, which enforces them on the command line, and
:mod:`a2data.metadata`, which checks them on every load of a dataset."""

from __future__ import annotations

from .entrances import EntranceConfig
from .errors import InputError
from .expert import ExpertConfig
from .navmap import NavMapConfig
from .paths import PathConfig
from .render import RenderConfig
from .sampling import SamplingConfig
from .vln.chain import VLNConfig

MAX_EPISODES_PER_SCENE = 10_000_000
"""Largest --episodes-per-scene accepted (the paper uses 9,000)."""
MAX_SHARD_SIZE = 100_000
"""Largest --shard-size accepted: a worker holds one shard's episodes in memory."""
MAX_SEED = 2**63 - 1
"""Largest |seed| recorded (seeds are int64 in the shards)."""


SECTIONS = {"navmap": NavMapConfig, "entrances": EntranceConfig, "paths": PathConfig, "render": RenderConfig,
            "sampling": SamplingConfig, "expert": ExpertConfig, "vln": VLNConfig}
"""The sections of a build's recorded settings and the config class each one holds."""


def with_defaults(settings: dict) -> dict:
    """``settings`` as recorded, with each section's fields that the recording version did not
    have yet filled in with their defaults (as JSON values). A field is added with the
    behaviour before it as its default, so an older dataset's settings then compare equal to
    this version's for the same build."""
    import dataclasses

    from .jsontypes import to_json

    out = dict(settings)
    for name, cls in SECTIONS.items():
        if isinstance(out.get(name), dict):
            defaults = to_json({f.name: getattr(cls(), f.name) for f in dataclasses.fields(cls)})
            out[name] = {**{k: v for k, v in defaults.items() if k not in out[name]}, **out[name]}
    return out


def recorded_settings_problems(settings: dict, where: str) -> list[str]:
    """What is wrong with the ``settings`` an ``info.json`` records (empty: nothing): each
    section through the config class the CLI fills, with its types and bounds, and the
    counts within the bounds :class:`BuildConfig` enforces."""
    from .jsontypes import config_from_json

    sections = SECTIONS
    problems = []
    for name, cls in sections.items():
        if name in settings:
            try:
                config_from_json(cls, settings[name], f"{where}.{name}")
            except InputError as error:
                problems.append(str(error))
    for name, low, high in (("episodes_per_scene", 1, MAX_EPISODES_PER_SCENE), ("shard_size", 1, MAX_SHARD_SIZE),
                            ("seed", -MAX_SEED - 1, MAX_SEED)):
        value = settings.get(name)
        if name in settings and not (isinstance(value, int) and not isinstance(value, bool) and low <= value <= high):
            problems.append(f"{where}.{name}: expected an int in {low:,}..{high:,}, got {str(value)[:40]!r}")
    return problems

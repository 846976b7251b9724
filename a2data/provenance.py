"""What made a dataset's bytes, besides its scenes, settings and seed: the versions of the
libraries whose arithmetic or file format reaches the shards, and the C libraries behind them.

A build records :func:`environment` with each action (``meta/info.json``
``actions[<action>].environment``); ``a2data verify`` prints it and names what differs on
the machine it runs on, and ``build --resume`` refuses to mix shards of two environments,
naming the package. The lock (``requirements/lock.txt``) pins every one of them.

How each one shapes the bytes:

- ``pyarrow``: writes the Parquet files (and its version into their footer), so every shard
  file's sha256 changes with it, even when every row is the same;
- ``manifold3d``: triangulates the generated houses' walls (another triangulation changes
  pixels where rays meet the new edges);
- ``numpy``, ``scipy``, ``opencv``: map building, sampling and image arithmetic;
- ``numba`` and ``llvmlite``: compile the path, expert, shading and PNG loops;
- ``embreex``: which face a ray meets (where it meets it, and which face a ray on a shared
  edge meets, are recomputed in double precision,
  :mod:`a2data.hitrefine`, so Embree's own rounding does not reach the shards);
- ``trimesh``, ``pillow``: read meshes and textures of mesh scenes;
- ``zlib``: compresses the goal-view PNGs.
"""

from __future__ import annotations

import platform
import zlib
from importlib import metadata
from typing import Mapping

PACKAGES: dict[str, tuple[str, ...]] = {
    "numpy": ("numpy",),
    "scipy": ("scipy",),
    "numba": ("numba",),
    "llvmlite": ("llvmlite",),
    "embreex": ("embreex",),
    "manifold3d": ("manifold3d",),
    "trimesh": ("trimesh",),
    "opencv": ("opencv-python-headless", "opencv-python", "opencv-contrib-python-headless", "opencv-contrib-python"),
    "pyarrow": ("pyarrow",),
    "pillow": ("pillow",),
}
"""Recorded name → the distributions that provide it (the first one installed is read)."""

ABSENT = "absent"


def package_version(name: str) -> str:
    """Installed version of recorded package ``name`` (:data:`PACKAGES`), or ``"absent"``."""
    for distribution in PACKAGES[name]:
        try:
            return metadata.version(distribution)
        except metadata.PackageNotFoundError:
            continue
    return ABSENT


def cpu_level() -> str:
    """The machine and the highest x86-64 micro-architecture level numpy found on it
    (``x86_64 X86_V3`` on an AVX2 machine, ``X86_V4`` with AVX-512); the machine alone elsewhere."""
    machine = platform.machine()
    try:
        from numpy._core._multiarray_umath import __cpu_features__ as features
    except ImportError:  # numpy < 2
        try:
            from numpy.core._multiarray_umath import __cpu_features__ as features
        except ImportError:
            return machine
    levels = [level for level, needs in _X86_LEVELS if all(features.get(f) for f in needs)]
    return f"{machine} {levels[0]}" if levels else machine


_X86_LEVELS = (
    ("X86_V4", ("AVX512F", "AVX512CD", "AVX512BW", "AVX512DQ", "AVX512VL")),
    ("X86_V3", ("AVX2", "FMA3", "F16C")),
    ("X86_V2", ("SSE42", "POPCNT")),
)
"""x86-64 micro-architecture levels by the CPU features numpy reports (every numpy 2 names
these features; only some versions name the levels themselves)."""


def environment() -> dict[str, str]:
    """Versions that shape a build's bytes, as recorded in ``info.json``: every package of
    :data:`PACKAGES`, ``python``, ``zlib`` (the runtime library's version) and ``cpu``."""
    recorded = {name: package_version(name) for name in PACKAGES}
    recorded["python"] = platform.python_version()
    recorded["zlib"] = zlib.ZLIB_RUNTIME_VERSION
    recorded["cpu"] = cpu_level()
    return recorded


def differences(recorded: Mapping[str, str], current: Mapping[str, str] | None = None) -> list[str]:
    """What differs between a recorded environment and ``current`` (default: this one), one
    ``"numpy 2.3.5 there, 2.4.6 here"`` per entry, in :func:`environment`'s order. Entries one
    of them does not have are skipped (a record from another version of the toolkit).

    >>> differences({"numpy": "2.3.5", "zlib": "1.3"}, {"numpy": "2.4.6", "zlib": "1.3", "cpu": "x86_64"})
    ['numpy 2.3.5 there, 2.4.6 here']
    >>> differences({}, {"numpy": "2.4.6"})
    []
    """
    current = environment() if current is None else current
    return [f"{name} {recorded[name]} there, {current[name]} here"
            for name in current if name in recorded and str(recorded[name]) != str(current[name])]


ORDER = (*PACKAGES, "python", "zlib", "cpu")
"""The entries of :func:`environment`, in the order they are printed."""


def describe(recorded: Mapping[str, str]) -> str:
    """One line, in :data:`ORDER` (entries it does not know last):
    ``numpy 2.4.6, scipy 1.17.1, …, cpu x86_64 X86_V3``."""
    rank = {name: i for i, name in enumerate(ORDER)}
    names = sorted(recorded, key=lambda name: (rank.get(name, len(rank)), name))
    return ", ".join(f"{name} {recorded[name]}" for name in names)

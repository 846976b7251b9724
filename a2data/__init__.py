"""a2data: action-aware zero-shot navigation data (A²Nav).

Scenes → navigable maps → regions and entrances → action-specific episodes →
goal images → versioned Parquet shards. Importing a2data never imports torch.
"""

from __future__ import annotations

try:
    from importlib.metadata import PackageNotFoundError, version

    __version__ = version("a2nav-toolkit")
except PackageNotFoundError:  # running from a source tree that is not installed
    __version__ = "0+unknown"

__all__ = ["Dataset", "Episode", "__version__", "open_dataset"]


def __getattr__(name: str):
    # The reader loads lazily so that `import a2data` stays light.
    if name in ("open_dataset", "Dataset", "Episode"):
        from . import reader

        return getattr(reader, name)
    raise AttributeError(f"module 'a2data' has no attribute {name!r}")

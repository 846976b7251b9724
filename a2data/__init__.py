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

__all__ = ["__version__"]

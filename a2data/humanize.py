"""Durations, sizes and rate estimates the way a person reads them (command output).

>>> format_duration(42), format_duration(1124), format_duration(9000), format_duration(1.05e6)
('42 s', '19 min', '2.5 h', '12.2 days')
>>> format_bytes(812), format_bytes(23_456_789), format_bytes(3.2e9)
('812 B', '23.5 MB', '3.2 GB')
>>> rate_estimate(64, 9.0, 8000, "images")
'≈ 19 min for 8000 images at 7.1 images/s'
"""

from __future__ import annotations


def format_duration(seconds: float) -> str:
    """A duration the way a person says it: seconds, minutes, hours or days."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 90 * 60:
        return f"{seconds / 60:.0f} min"
    if seconds < 48 * 3600:
        return f"{seconds / 3600:.1f} h"
    return f"{seconds / 86400:.1f} days"


def rate_estimate(done: int, seconds: float, total: int, unit: str) -> str:
    """``≈ <time> for <total> <unit> at <rate> <unit>/s`` from ``done`` items in ``seconds``."""
    rate = done / max(seconds, 1e-9)
    return f"≈ {format_duration(total / rate)} for {total} {unit} at {rate:.1f} {unit}/s"


def format_bytes(size: float) -> str:
    """A size in decimal units (kB = 1000 B), as ``du --si`` and file managers show it."""
    if size < 1000:
        return f"{size:.0f} B"
    for unit in ("kB", "MB"):
        size /= 1000
        if size < 1000:
            return f"{size:.1f} {unit}"
    return f"{size / 1000:.1f} GB"

"""docs/layout.md lists every module of a2data in its stage: a new module that is not
placed there fails here."""

from __future__ import annotations

import re
from pathlib import Path

import a2data

LAYOUT = Path(__file__).resolve().parents[1] / "docs" / "layout.md"


def test_every_a2data_module_and_sub_package_has_a_stage():
    root = Path(a2data.__file__).parent
    names = {p.stem for p in root.glob("*.py") if p.stem != "__init__"}
    names |= {f"{p.name}/" for p in root.iterdir() if (p / "__init__.py").is_file()}
    table = "\n".join(line for line in LAYOUT.read_text().splitlines() if line.startswith("| "))
    listed = set(re.findall(r"`([A-Za-z_]+/?)`", table))
    assert not names - listed, f"modules of a2data missing from {LAYOUT.name}'s stage table: {sorted(names - listed)}"
    assert not {n for n in listed - names if n.endswith("/")}, "sub-packages in the table that a2data lacks"

"""notebooks/explore.ipynb runs top to bottom from an empty folder (nbclient, own kernel)."""

from __future__ import annotations

import shutil
from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOK = Path(__file__).resolve().parents[1] / "notebooks" / "explore.ipynb"
TIMEOUT_S = 120
"""Per-cell limit; the whole notebook takes well under a minute."""


def test_explore_notebook_runs_from_a_clean_folder(tmp_path):
    notebook = nbformat.read(NOTEBOOK, as_version=4)
    shutil.copy(NOTEBOOK, tmp_path / NOTEBOOK.name)
    client = NotebookClient(notebook, timeout=TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = {i: cell.get("outputs", []) for i, cell in enumerate(notebook.cells) if cell.cell_type == "code"}
    errors = [o for cell in outputs.values() for o in cell if o.get("output_type") == "error"]
    assert not errors
    images = [o for cell in outputs.values() for o in cell if "image/png" in o.get("data", {})]
    assert len(images) == 2  # goal images, top-down paths
    text = "".join(o.get("text", "") for cell in outputs.values() for o in cell)
    assert "clean (" in text
    assert (tmp_path / "explore-data" / "episodes.rrd").stat().st_size > 0
    assert sorted(p.name for p in (tmp_path / "explore-data" / "dataset" / "data").iterdir()) == sorted(
        ["goTo", "goPast", "goInto", "goThrough", "exit"])

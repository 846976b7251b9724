"""The notebooks run top to bottom from an empty folder (nbclient, own kernel):
explore.ipynb as it is, train.ipynb with small sizes put into its parameters cell."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import nbformat
from nbclient import NotebookClient

NOTEBOOKS = Path(__file__).resolve().parents[1] / "notebooks"
NOTEBOOK = NOTEBOOKS / "explore.ipynb"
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


TRAIN_TEST_PARAMETERS = """
TRAIN_SCENES = ["procedural:7", "procedural:8"]
VAL_SCENES = ["procedural:100"]
TRAIN_EPISODES_PER_SCENE = 3
VAL_EPISODES_PER_SCENE = 2
CLIP_MODEL = "ViT-S-32"
TOTAL_STEPS = 60
EVAL_EPISODES = 2
"""
"""Sizes that keep train.ipynb well under a minute (after its own parameters, as papermill injects them)."""


def test_train_notebook_builds_trains_evaluates_and_plots(tmp_path):
    notebook = nbformat.read(NOTEBOOKS / "train.ipynb", as_version=4)
    index = next(i for i, cell in enumerate(notebook.cells) if "parameters" in cell.metadata.get("tags", []))
    notebook.cells.insert(index + 1, nbformat.v4.new_code_cell(TRAIN_TEST_PARAMETERS))
    client = NotebookClient(notebook, timeout=TIMEOUT_S, kernel_name="python3",
                            resources={"metadata": {"path": str(tmp_path)}})
    client.execute()
    outputs = [o for cell in notebook.cells if cell.cell_type == "code" for o in cell.get("outputs", [])]
    assert not [o for o in outputs if o.get("output_type") == "error"]
    assert len([o for o in outputs if "image/png" in o.get("data", {})]) == 1  # learning curve + eval bars
    work = tmp_path / "train-data"
    results = json.loads((work / "comparison.json").read_text())
    assert set(results) == {"navigator", "random", "expert"} and all(r["episodes"] == 2 for r in results.values())
    assert results["expert"]["success"] == 1.0 and results["expert"]["spl"] > 0.8
    assert all(0.0 <= r[m] <= 1.0 for r in results.values() for m in ("success", "spl", "soft_spl", "angle_success"))
    assert "".join(o.get("text", "") for o in outputs).count("    policy           success") == 1
    run = work / "runs" / "goInto-bc"
    assert list((run / "checkpoints").glob("ckpt-*.pt")) and (run / "metrics.csv").stat().st_size > 0

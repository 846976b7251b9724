"""`a2data embed` on a small generated dataset: shapes and order, equality with a direct
CLIP forward, resume (skip, redo a tampered shard), offline weight errors, no torch at import."""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dataset_fixtures import build_dataset

from a2data.cli import embed as embed_cli
from a2data.embed import (
    EmbedConfig,
    embed_dataset,
    embedding_info,
    embedding_path,
    encode_images,
    load_clip,
    load_embeddings,
)
from a2data.errors import DatasetError, InputError
from a2data.shards import DatasetLayout, read_shard_records, read_shards_table

ROOT = Path(__file__).resolve().parents[1]
#: A small open_clip model that builds in well under a second with random weights.
MODEL = "ViT-S-32"


def embed(*argv: str) -> int:
    parser = argparse.ArgumentParser()
    embed_cli.add_arguments(parser)
    return embed_cli.run(parser.parse_args([*argv, "--no-progress"]))


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("embed"), ("procedural:3",), ("goTo",), episodes=5, shard_size=2)


def test_embeddings_align_with_shards_and_match_a_direct_forward(dataset):
    assert embed(str(dataset), "--clip-model", MODEL, "--clip-pretrained", "none", "--batch-size", "3") == 0
    rows = read_shards_table(DatasetLayout(dataset))
    assert len(rows) == 3  # 5 episodes in shards of 2
    info = embedding_info(dataset)
    assert info["clip_model"] == MODEL and info["weights"] == "random:0" and info["dim"] == 384
    for row in rows:
        npy = embedding_path(dataset, MODEL, "goTo", row["scene_id"], row["shard_index"])
        array = np.load(npy)
        assert array.shape == (row["rows"], 384) and array.dtype == np.float32
        sidecar = json.loads(npy.with_suffix(".json").read_text())
        assert sidecar["shard_sha256"] == row["sha256"] and sidecar["rows"] == row["rows"]
    scene = rows[0]["scene_id"]
    table = load_embeddings(dataset, "goTo", scene)
    assert table.shape == (5, 384)
    records = [r for row in rows for r in read_shard_records(DatasetLayout(dataset).resolve(row["path"]))]
    assert [r.episode_id for r in records] == list(range(5))
    model, preprocess, _ = load_clip(MODEL, pretrained="none")
    direct = encode_images(model, preprocess, [r.goal_image for r in records])
    np.testing.assert_allclose(table, direct, rtol=1e-4, atol=1e-4)
    # different goal images give different embeddings
    assert np.linalg.matrix_rank(table) == 5


def test_resume_skips_complete_shards_and_redoes_a_tampered_one(dataset):
    config = EmbedConfig(dataset, clip_model=MODEL, pretrained="none", progress=False)
    embed_dataset(config)
    again = embed_dataset(config)
    assert (again.embedded, again.skipped) == (0, 3)
    rows = read_shards_table(DatasetLayout(dataset))
    npy = embedding_path(dataset, MODEL, "goTo", rows[1]["scene_id"], 1)
    before = np.load(npy)
    sidecar = npy.with_suffix(".json")
    meta = json.loads(sidecar.read_text())
    sidecar.write_text(json.dumps({**meta, "shard_sha256": "0" * 64}))  # as if made for another shard
    np.save(npy, np.zeros_like(before))
    with pytest.raises(DatasetError, match="a2data embed"):
        load_embeddings(dataset, "goTo", rows[1]["scene_id"])
    redone = embed_dataset(config)
    assert (redone.embedded, redone.skipped) == (1, 2)
    np.testing.assert_array_equal(np.load(npy), before)
    assert not list(npy.parent.glob(".*tmp*"))


def test_weights_that_are_not_here_give_clear_errors(dataset, tmp_path):
    with pytest.raises(InputError, match="not in open_clip's cache.*--clip-weights"):
        load_clip("RN50", pretrained="openai", cache_dir=tmp_path)
    with pytest.raises(InputError, match="no such file"):
        EmbedConfig(dataset, clip_model="RN50", weights=tmp_path / "missing.pt")
    with pytest.raises(InputError, match="not an open_clip model"):
        load_clip("RN5O", pretrained="none")
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not weights")
    with pytest.raises(InputError, match="cannot build CLIP"):
        load_clip(MODEL, weights=bad)


def test_missing_embeddings_name_the_command(dataset, tmp_path):
    with pytest.raises(DatasetError, match="a2data embed"):
        load_embeddings(tmp_path, "goTo", "procedural-3")
    with pytest.raises(DatasetError, match="no goTo shards"):
        load_embeddings(dataset, "goTo", "procedural-99", MODEL)


def test_weights_file_replaces_random_embeddings_only_with_overwrite(dataset, tmp_path):
    import torch

    model, _, _ = load_clip(MODEL, pretrained="none")
    with torch.no_grad():
        for p in model.parameters():
            p.mul_(0.5)
    weights = tmp_path / "half.pt"
    torch.save(model.state_dict(), weights)
    with pytest.raises(InputError, match="--overwrite"):
        embed_dataset(EmbedConfig(dataset, clip_model=MODEL, weights=weights, progress=False))
    result = embed_dataset(EmbedConfig(dataset, clip_model=MODEL, weights=weights, overwrite=True, progress=False))
    assert result.embedded == 3 and result.info["weights"].startswith("sha256:")
    assert load_embeddings(dataset, "goTo", "procedural-3").shape == (5, 384)


def test_scene_limits_the_shards_and_the_start_prints_an_estimate(tmp_path, capsys):
    import re

    two = build_dataset(tmp_path, ("procedural:3", "procedural:7"), ("goTo",), episodes=2, shard_size=2)
    capsys.readouterr()
    assert embed(str(two), "--clip-model", MODEL, "--clip-pretrained", "none", "--scene", "procedural-7",
                 "--batch-size", "1") == 0
    out = capsys.readouterr().out
    assert "a2data embed: 2 goal images in 1 shard(s) of 1 scene(s); loading CLIP ViT-S-32 on cpu" in out
    assert re.search(r"≈ \d+ s for 2 images at [\d.]+ images/s on cpu \(--device cuda on a GPU\)", out)
    assert load_embeddings(two, "goTo", "procedural-7").shape == (2, 384)
    with pytest.raises(DatasetError):
        load_embeddings(two, "goTo", "procedural-3")
    with pytest.raises(InputError, match=r"no shards of scene\(s\) procedural-9 \(it has 2: procedural-3, procedural-7\)"):
        embed(str(two), "--clip-model", MODEL, "--clip-pretrained", "none", "--scene", "procedural-9")


def test_importing_a2data_embed_does_not_import_torch():
    code = "import sys, a2data, a2data.embed, a2data.cli.embed; assert 'torch' not in sys.modules, 'torch imported'"
    subprocess.run([sys.executable, "-c", code], check=True, cwd=ROOT)


def test_every_command_with_a_missing_weights_file_says_how_to_get_it(dataset, tmp_path, capsys):
    """No FileNotFoundError traceback: the one error line names the file and the fetch command."""
    from a2data.cli import main as a2data_main
    from a2data.embed import CLIP_WEIGHTS_FETCH
    from a2train.cli import main as a2train_main

    missing = tmp_path / "RN50-openai.pt"
    with pytest.raises(InputError, match="no such file"):
        load_clip("RN50", weights=missing)
    for main, argv in (
            (a2data_main, ["embed", str(dataset), "--clip-weights", str(missing)]),
            (a2data_main, ["scene", "procedural:3?regions=infer", "--room-labels", "clip", "--clip-weights", str(missing)]),
            (a2train_main, ["parse", "Walk past the couch.", "--parser", "llm", "--clip-model", "RN50",
                            "--clip-weights", str(missing)]),
            (a2train_main, ["finetune", "--data", str(dataset), "--action", "goInto", "--init", str(missing)])):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert "Traceback" not in err and str(missing) in err and len(err.strip().splitlines()) == 1, err
        if "--clip-weights" in argv:
            assert "no such file" in err and CLIP_WEIGHTS_FETCH in err and "README: Weights" in err

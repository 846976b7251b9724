"""``a2train vln-eval --vlnce``: VLN-CE episode files (R2R and RxR layouts) written here in
their real formats, scenes resolved as habitat resolves ``scene_id``, the round trip
through ``a2data export vlnce`` + ``a2data scene --export``, FG-R2R gold sub-tasks with
the Table-5 print, and CSR between two reports."""

from __future__ import annotations

import gzip
import json
import math
from pathlib import Path

import numpy as np
import pytest

from dataset_fixtures import build_dataset, run_command

from a2data.errors import InputError
from a2train.cli import main
from a2train.vln.evaluation import VLNEvalConfig, csr_table, format_subtask_table, format_table, read_report, vln_eval
from a2train.vln.vlnce import gt_path, read_benchmark, resolve_scene

SCENE = "procedural:3"


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("vlnce"), [SCENE], ["vln"], 3, shard_size=3, manifest_name="val.txt")


@pytest.fixture(scope="module")
def exported(dataset, tmp_path_factory):
    """The dataset as VLN-CE R2R files (gt at the dataset's 30° turns) and its scene as
    ``a2data scene --export`` writes it, under a habitat-style scenes_dir."""
    root = tmp_path_factory.mktemp("r2r")
    out = root / "r2r"
    assert run_command("export", ["vlnce", str(dataset), "--out", str(out), "--scenes-dir", str(out),
                                  "--turn-deg", "30"]) == 0
    scenes = root / "scenes_dir"
    assert run_command("scene", [SCENE, "--export", str(scenes / "scenes")]) == 0
    return out / "val" / "val.json.gz", scenes


def write_json_gz(path: Path, document) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    with gzip.open(path, "wt", encoding="utf-8") as f:
        json.dump(document, f)
    return path


def test_the_round_trip_gives_the_same_per_episode_results(dataset, exported, tmp_path, capsys):
    """vln-eval on the dataset and through --vlnce on its export agree episode by episode,
    for random, a navigator with CLIP text goals, and the expert."""
    import torch

    from a2train.checkpoint import save_checkpoint
    from a2train.policy import PolicyConfig, ZSONPolicy

    file, scenes = exported
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "goto.pt", ZSONPolicy(PolicyConfig.small(goal_dim=384, image_size=32)),
                           config={"goal": {"source": "clip"}})
    common = dict(navigators=(("goTo", ckpt),), goal="text", rows=("random", "goto", "expert"), m_s=6, m_e=12,
                  limit=2, clip_model="ViT-S-32", clip_pretrained="none", progress=False)
    ours = vln_eval(VLNEvalConfig(episodes=dataset, **common))
    theirs = vln_eval(VLNEvalConfig(vlnce=file, scenes_dir=scenes, **common))
    assert theirs["config"]["layout"] == "r2r" and theirs["config"]["m_s"] == 6
    for row in common["rows"]:
        a, b = ours["per_episode"][row], theirs["per_episode"][row]
        assert len(a) == len(b) == 2
        # region success needs the dataset's sub-task paths and regions, which a VLN-CE file lacks
        assert all(e["subtask_region_success"] == [] for e in b)
        strip = lambda episodes: [{k: v for k, v in e.items() if k != "subtask_region_success"} for e in episodes]
        assert strip(a) == strip(b), row
    assert theirs["rows"]["expert"]["ndtw"] == 1.0 and theirs["rows"]["expert"]["subtask_success"] == 1.0
    # and through the CLI, with the paper's R2R m_s by default
    capsys.readouterr()
    assert main(["vln-eval", "--vlnce", str(file), "--scenes-dir", str(scenes), "--rows", "expert", "--no-progress",
                 "--json"]) == 0
    report = json.loads(capsys.readouterr().out)
    assert report["config"]["m_s"] == 100 and report["rows"]["expert"]["success"] == 1.0


def test_scenes_resolve_as_habitat_resolves_scene_id(tmp_path):
    scan = tmp_path / "mp3d" / "abc" / "abc.glb"
    scan.parent.mkdir(parents=True)
    scan.write_bytes(b"")
    assert resolve_scene("mp3d/abc/abc.glb", tmp_path) == str(scan)
    scan.with_suffix(".house").write_text("")
    assert resolve_scene("mp3d/abc/abc.glb", tmp_path) == f"mp3d:{scan.with_suffix('.house')}"
    with pytest.raises(InputError, match="pass --scenes-dir"):
        resolve_scene("mp3d/abc/abc.glb", None)
    with pytest.raises(InputError, match="neither .*mp3d/xyz/xyz.glb nor .*xyz.house exists"):
        resolve_scene("mp3d/xyz/xyz.glb", tmp_path)
    assert gt_path(Path("a/val_unseen/val_unseen_guide.json.gz")) == Path("a/val_unseen/val_unseen_guide_gt.json.gz")


def _episode(i: int, scene_id: str, text: str, **instruction) -> dict:
    return {"episode_id": i, "trajectory_id": 100 + i, "scene_id": scene_id,
            "start_position": [0.0, 0.0, 0.0], "start_rotation": [0.0, 0.0, 0.0, 1.0],
            "goals": [{"position": [2.0, 0.0, 0.0], "radius": 3.0}],
            "reference_path": [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]],
            "instruction": {"instruction_text": text, **instruction}, "info": {"geodesic_distance": 2.0}}


def test_rxr_files_filter_by_language_and_take_m_s_50(tmp_path):
    scene = tmp_path / "mp3d" / "s1" / "s1.glb"
    scene.parent.mkdir(parents=True)
    scene.write_bytes(b"")
    episodes = [_episode(1, "mp3d/s1/s1.glb", "walk to the sofa", language="en-US", instruction_id=1),
                _episode(2, "mp3d/s1/s1.glb", "सोफे तक चलें", language="hi-IN", instruction_id=2),
                _episode(3, "mp3d/s1/s1.glb", "walk to the bed", language="en-IN", instruction_id=3)]
    file = write_json_gz(tmp_path / "val_unseen" / "val_unseen_guide.json.gz", {"episodes": episodes})
    write_json_gz(gt_path(file), {str(e["episode_id"]): {"locations": e["reference_path"], "actions": [1, 1, 1, 1, 0]}
                                  for e in episodes})
    bench = read_benchmark(file, tmp_path, language="en")
    assert bench.layout == "rxr" and [r.episode.episode_id for r in bench.records] == [1, 3]
    assert [r.episode.scene_id for r in bench.records] == ["s1", "s1"]
    assert len(read_benchmark(file, tmp_path).records) == 3
    from a2train.vln.vlnce import default_max_subtask_steps

    assert default_max_subtask_steps(bench.layout) == 50
    with pytest.raises(InputError, match="no episodes in language 'te'"):
        read_benchmark(file, tmp_path, language="te")


def test_bad_vlnce_files_name_the_episode_and_field(tmp_path):
    scene = tmp_path / "s.glb"
    scene.write_bytes(b"")
    good = _episode(1, str(scene), "go to the sofa")
    bad = dict(_episode(2, str(scene), "go"), start_rotation=[0, 0, 1])
    file = write_json_gz(tmp_path / "val" / "val.json.gz", {"episodes": [good, bad, _episode(3, str(scene), "x")]})
    write_json_gz(gt_path(file), {"1": {"locations": good["reference_path"]}, "2": {"locations": good["reference_path"]}})
    with pytest.raises(InputError) as error:
        read_benchmark(file)
    text = str(error.value)
    assert "episode 1 (episode_id 2): missing or invalid start_rotation (4 numbers" in text
    assert "episode 2 (episode_id 3): " in text and "val_gt.json.gz has no finite (m, 3) 'locations'" in text
    with pytest.raises(InputError, match="--language en: the file's instructions carry no language"):
        read_benchmark(file, language="en")
    with pytest.raises(InputError, match="expected .*episodes"):
        read_benchmark(write_json_gz(tmp_path / "other.json.gz", [1, 2]))
    # gold sub-tasks asked of a file that has none
    write_json_gz(gt_path(file), {"1": {"locations": good["reference_path"]}})
    write_json_gz(file, {"episodes": [good]})
    with pytest.raises(InputError, match="carry no gold sub-tasks: pass --fgr2r FILE"):
        vln_eval(VLNEvalConfig(vlnce=file, rows=("expert",), progress=False))


def test_fgr2r_sub_instructions_are_gold_sub_tasks_and_the_table_has_the_papers_columns(tmp_path):
    scene = tmp_path / "s.glb"
    scene.write_bytes(b"")
    text = "Walk out of the bedroom. Go past the sofa and stop at the table."
    episode = _episode(7, str(scene), text)
    episode["reference_path"] = [[float(x), 0.0, 0.0] for x in range(5)]
    fgr2r = tmp_path / "FGR2R_val_unseen.json"
    fgr2r.write_text(json.dumps([{
        "path_id": 107, "instructions": [text],
        "new_instructions": repr([[["walk", "out", "of", "the", "bedroom"],
                                   ["go", "past", "the", "sofa"], ["and", "stop", "at", "the", "table"]]]),
        "chunk_view": [[[1, 2], [2, 4], [4, 5]]]}]))
    file = write_json_gz(tmp_path / "val_unseen" / "val_unseen.json.gz", {"episodes": [episode], "instruction_vocab": {}})
    write_json_gz(gt_path(file), {"7": {"locations": episode["reference_path"]}})
    record = read_benchmark(file, fgr2r=fgr2r).records[0]
    assert [(s.action, s.landmark, s.kind) for s in record.subtasks] == [
        ("exit", "bedroom", "region"), ("goPast", "sofa", "object"), ("goTo", "table", "object")]
    assert [s.goal_position[0] for s in record.subtasks] == [1.0, 3.0, 4.0]
    fgr2r.write_text(json.dumps([{"path_id": 999, "instructions": [text], "new_instructions": "[[['a']]]",
                                  "chunk_view": [[[1, 5]]]}]))
    with pytest.raises(InputError, match="no FG-R2R path with path_id 107"):
        read_benchmark(file, fgr2r=fgr2r)
    # the Table-5 print: rows the navigators, columns the paper's five sub-task types
    report = {"rows": {"goto": {"subtask_type_success": {"goTo/object": [0.5, 0.1, 10], "exit/region": [0.2, 0.05, 4]}},
                       "a2nav": {"subtask_type_success": {"exit/region": [0.4, 0.1, 4]}}}}
    table = format_subtask_table(report).splitlines()
    assert table[1].split()[1:] == ["(goTo,", "object)", "(goPast,", "object)", "(goInto,", "region)",
                                    "(goThrough,", "region)", "(exit,", "region)"]
    assert "0.500±0.100 (10)" in table[2] and table[3].split()[1] == "—" and "0.400±0.100 (4)" in table[3]


def test_csr_between_two_reports_and_a_nan_csr_says_why(tmp_path, capsys):
    def report(sr_goto, sr_a2nav):
        rows = {r: {"success": s, "spl": 0.0, "navigation_error": 1.0, "oracle_success": 0.0, "ndtw": 0.5, "sdtw": 0.0,
                    "subtask_success": 0.0, "episodes": 4, "path_over_shortest": 1.0,
                    **{f"{m}_ci95": 0.0 for m in ("success", "spl", "navigation_error", "oracle_success", "ndtw",
                                                   "sdtw", "subtask_success")}}
                for r, s in (("goto", sr_goto), ("a2nav", sr_a2nav))}
        return {"rows": rows, "csr_a2nav_goto": (1 - abs(sr_goto - sr_a2nav) / max(sr_goto, sr_a2nav))
                if max(sr_goto, sr_a2nav) else math.nan}

    r2r, rxr = tmp_path / "r2r.json", tmp_path / "rxr.json"
    r2r.write_text(json.dumps(report(0.2, 0.0)))
    rxr.write_text(json.dumps(report(0.1, 0.0)))
    lines = csr_table(read_report(r2r), read_report(rxr)).splitlines()
    assert lines[1].split() == ["goto", "0.200", "0.100", "0.500"] and lines[2].split()[-1] == "nan"
    assert "nan where both success rates are 0" in lines[-1]
    assert "CSR(a2nav, goto) = nan (both success rates are 0" in format_table(report(0.0, 0.0))
    assert main(["vln-csr", str(r2r), str(rxr)]) == 0 and "0.500" in capsys.readouterr().out
    (tmp_path / "bad.json").write_text("{}")
    assert main(["vln-csr", str(r2r), str(tmp_path / "bad.json")]) == 2
    assert "expected a vln-eval report" in capsys.readouterr().err


def test_an_r2r_file_on_an_mp3d_scan_plays_through_its_house_file(tmp_path, capsys):
    """scene_id mp3d/<scan>/<scan>.glb under --scenes-dir, read with the .house beside it;
    no gold sub-tasks in a real R2R file, so the rule parser's; the level from the start's
    height (the scan has two floors)."""
    import formats

    scenes = tmp_path / "scene_datasets"
    formats.write_mp3d(scenes / "mp3d" / "scan", name="scan", mesh="glb")
    path = [[2.0, 0.0, -1.0], [4.0, 0.0, -1.8], [6.0, 0.0, -2.2]]
    episode = dict(_episode(1, "mp3d/scan/scan.glb", "Walk out of the bedroom and go into the kitchen."),
                   start_position=path[0], goals=[{"position": path[-1], "radius": 3.0}], reference_path=path)
    file = write_json_gz(tmp_path / "R2R_VLNCE_v1-3_preprocessed" / "val_unseen" / "val_unseen.json.gz",
                         {"episodes": [episode], "instruction_vocab": {"word_list": []}})
    write_json_gz(gt_path(file), {"1": {"locations": path, "actions": [1] * 8 + [0], "forward_steps": 8}})
    assert main(["vln-eval", "--vlnce", str(file), "--scenes-dir", str(scenes), "--subtasks", "rules",
                 "--rows", "random", "expert", "--no-progress", "--save", str(tmp_path / "r2r.json")]) == 0
    out = capsys.readouterr().out
    report = read_report(tmp_path / "r2r.json")
    assert report["config"]["layout"] == "r2r" and report["config"]["m_s"] == 100
    expert = report["per_episode"]["expert"][0]
    assert expert["key"] == ["scan", 1] and expert["success"] == 1.0 and expert["ndtw"] == 1.0
    assert report["per_episode"]["random"][0]["subtask_success"] == []  # nothing gold to score sub-tasks on
    assert "expert" in out and "± :" in out


def test_vln_eval_options_name_what_is_wrong(exported, tmp_path, capsys):
    file, scenes = exported
    assert main(["vln-eval", "--episodes", str(tmp_path), "--scenes-dir", str(scenes), "--rows", "expert"]) == 2
    assert "--scenes-dir go with --vlnce, not --episodes" in capsys.readouterr().err
    assert main(["vln-eval", "--vlnce", str(file), "--scenes-dir", str(scenes), "--navigator", "goTo=x.pt",
                 "--rows", "goto"]) == 2
    assert "no such checkpoint" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["vln-eval", "--rows", "expert"])  # neither --episodes nor --vlnce
    assert "one of the arguments --episodes --vlnce is required" in capsys.readouterr().err


def test_vlnce_episodes_need_text_goals_for_navigators(exported, tmp_path):
    import torch

    from a2train.checkpoint import save_checkpoint
    from a2train.policy import PolicyConfig, ZSONPolicy

    file, scenes = exported
    torch.manual_seed(0)
    ckpt = save_checkpoint(tmp_path / "goto.pt", ZSONPolicy(PolicyConfig.small(goal_dim=16, image_size=32)),
                           config={"goal": {"source": "pixels", "pixel_dim": 16}})
    with pytest.raises(InputError, match="VLN-CE episodes carry no goal images; use --goal text"):
        vln_eval(VLNEvalConfig(vlnce=file, scenes_dir=scenes, navigators=(("goTo", ckpt),), rows=("goto",),
                               progress=False))

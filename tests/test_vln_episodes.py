"""VLN episodes: chains joined end to end, each sub-path by its action's rule; instructions the
rule parser recovers; VLN shards beside the other actions; the VLN-CE R2R export."""

from __future__ import annotations

import gzip
import math
import json
from pathlib import Path

import numpy as np
import pytest

from dataset_fixtures import build_dataset, run_command

from a2data.paths import Polyline, polyline_length
from a2data.reader import open_dataset
from a2data.sampling import SamplingConfig, prepare_scene
from a2data.scenes import load_scene
from a2data.scenes.furniture import CATEGORY_COLOURS
from a2data.scenes.floorplan import ROOM_TYPES
from a2data.shards import read_shards_table, DatasetLayout
from a2data.vln.chain import VLNConfig, footprint_distance
from a2data.vln.instructions import FINAL_PHRASES, PHRASES, write_instruction
from a2data.vln.record import vln_records
from a2data.vln.vlnce import EPISODE_KEYS, tokenize

SCENE = "procedural:3"
EPISODES = 6


@pytest.fixture(scope="module")
def dataset(tmp_path_factory) -> Path:
    return build_dataset(tmp_path_factory.mktemp("vln"), [SCENE], ["vln"], EPISODES, shard_size=3, manifest_name="val.txt")


@pytest.fixture(scope="module")
def records(dataset):
    return vln_records(open_dataset(dataset))


@pytest.fixture(scope="module")
def context():
    return prepare_scene(load_scene(SCENE))


def test_chains_join_end_to_end_and_obey_each_rule(records, context):
    sampling, config = SamplingConfig(), VLNConfig()
    assert len(records) == EPISODES
    objects = {o.id: o for o in context.scene.objects}
    regions = {r.region.id: r for r in context.regions}
    tol = 1e-6
    seen = set()
    for record in records:
        level = context.level(record.episode.level)
        assert config.min_subtasks <= len(record.subtasks) <= config.max_subtasks
        assert record.subtasks[0].path_start == 0 and record.subtasks[-1].path_end == len(record.episode.path) - 1
        for k, sub in enumerate(record.subtasks):
            seen.add(sub.action)
            xz = record.subpath(k)[:, [0, 2]]
            if k:
                assert sub.path_start == record.subtasks[k - 1].path_end
                assert np.array_equal(record.subpath(k)[0], record.subpath(k - 1)[-1])
            length = float(np.linalg.norm(np.diff(xz, axis=0), axis=1).sum())
            assert sampling.min_geodesic - tol <= length <= sampling.max_geodesic
            assert np.allclose(sub.goal_position, record.subpath(k)[-1])
            if sub.kind == "object":
                obj = objects[sub.object_id]
                assert sub.category == obj.category and config.landmark_word(obj.category) in sub.landmark
            if sub.action == "goTo":
                assert footprint_distance(xz[-1:], objects[sub.object_id])[0] <= config.object_reach + tol
            elif sub.action == "goPast":
                path = Polyline(np.ascontiguousarray(xz), polyline_length(xz))
                a, b = config.pass_window  # the closest approach lies in the middle part, not at the end
                window = np.array([path.at(s)[:2] for s in np.linspace(a, b, 16) * path.length])
                assert footprint_distance(window, objects[sub.object_id]).min() <= config.pass_distance + tol
                assert footprint_distance(xz[-1:], objects[sub.object_id])[0] > config.pass_distance
            else:
                region = regions[sub.region_id]
                assert sub.landmark == region.region.label
                inside = level.navmap.lookup(region.mask, xz, False)
                near = [np.linalg.norm(e.center[[0, 2]] - xz, axis=1) <= sampling.entrance_radius + tol
                        for e in region.entrances]
                if sub.action == "goInto":
                    assert inside[-1] and any(n[0] for n in near)
                elif sub.action == "exit":
                    assert inside[0] and not inside[-1] and any(n[-1] for n in near)
                else:  # goThrough: from near entrance A, across R, out near entrance B
                    assert inside.any() and not inside[-1]
                    assert any(n[0] for n in near) and any(n[-1] for n in near)
        spans = [s.span for s in record.subtasks]
        assert all(a < b for a, b in spans) and all(spans[i][1] <= spans[i + 1][0] for i in range(len(spans) - 1))
        for sub in record.subtasks:
            assert sub.landmark in record.instruction[sub.span[0]:sub.span[1]]
    assert len(seen) >= 3


def test_vln_build_is_deterministic_across_workers_and_verifies(dataset, tmp_path):
    assert run_command("verify", [str(dataset)]) == 0
    manifest = tmp_path / "val.txt"
    manifest.write_text(SCENE + "\n")
    out = tmp_path / "ds2"
    assert run_command("build", ["--action", "vln", "--scenes", str(manifest), "--out", str(out), "--episodes-per-scene",
                                 str(EPISODES), "--shard-size", "3", "--workers", "2", "--no-progress"]) == 0
    digests = lambda root: {r["path"]: r["sha256"] for r in read_shards_table(DatasetLayout(root))}  # noqa: E731
    assert digests(out) == digests(dataset)
    # the episode reader reads VLN shards as plain episodes too
    episode = open_dataset(dataset).episode("procedural-3", "vln", 0)
    assert episode.goal_radius == VLNConfig().success_distance and episode.expert_actions[-1] == 0


def test_templates_have_five_phrasings_per_action_and_rules_parser_recovers_them(records):
    from a2train.vln.evaluation import gold_pairs, parser_scores
    from a2train.vln.rules import parse_rules
    from a2train.vln.scoring import score

    assert all(len(p) >= 5 for p in PHRASES.values()) and FINAL_PHRASES["goTo"]
    rng = np.random.default_rng(7)
    objects = sorted(VLNConfig().landmark_word(c) for c in CATEGORY_COLOURS)
    rooms = sorted(ROOM_TYPES) + ["hallway"]
    attributes = ["{}", "large {}", "small {}", "{} in the kitchen", "{} in the living room"]

    class Sub:
        def __init__(self, action, landmark):
            self.action, self.landmark = action, landmark

    generated = []
    for _ in range(400):
        subs = []
        for _ in range(int(rng.integers(2, 6))):
            action = ["goTo", "goPast", "goInto", "goThrough", "exit"][int(rng.integers(5))]
            if action in ("goTo", "goPast"):
                landmark = attributes[int(rng.integers(len(attributes)))].format(objects[int(rng.integers(len(objects)))])
            else:
                landmark = rooms[int(rng.integers(len(rooms)))]
            if subs and subs[-1].landmark == landmark:
                continue  # chains never name one landmark twice in a row
            subs.append(Sub(action, landmark))
        text, _ = write_instruction(subs, rng)
        generated.append((text, subs))
    predicted = [[(s.action, s.landmark) for s in parse_rules(text)] for text, _ in generated]
    scores = score(predicted, [gold_pairs(gold) for _, gold in generated])
    assert scores.f1 >= 0.95, (scores.precision, scores.recall)
    assert parser_scores(records).f1 >= 0.95  # the built episodes' own instructions


def test_vlnce_export_reads_back(dataset, records, tmp_path):
    assert run_command("export", ["vlnce", str(dataset), "--out", str(tmp_path / "r2r")]) == 0
    with gzip.open(tmp_path / "r2r" / "val" / "val.json.gz", "rt") as f:
        document = json.load(f)
    with gzip.open(tmp_path / "r2r" / "val" / "val_gt.json.gz", "rt") as f:
        gt = json.load(f)
    vocab = document["instruction_vocab"]
    assert set(vocab) == {"word_list", "word2idx_dict", "itos", "stoi", "num_vocab", "UNK_INDEX", "PAD_INDEX"}
    assert vocab["itos"][vocab["PAD_INDEX"]] == "<pad>" and vocab["num_vocab"] == len(vocab["word_list"])
    episodes = document["episodes"]
    assert len(episodes) == len(records) and set(gt) == {str(e["episode_id"]) for e in episodes}
    by_key = {(r.episode.scene_id, r.episode.episode_id): r for r in records}
    for episode in episodes:
        assert set(episode) == set(EPISODE_KEYS)
        record = by_key[episode["info"]["scene"], episode["info"]["episode_index"]]
        text = episode["instruction"]["instruction_text"]
        assert text == record.instruction
        tokens = [t for t in episode["instruction"]["instruction_tokens"] if t != vocab["PAD_INDEX"]]
        assert [vocab["itos"][t] for t in tokens] == tokenize(text)
        assert len(episode["instruction"]["instruction_tokens"]) == 200
        assert np.allclose(episode["reference_path"], record.episode.path)
        assert episode["goals"] == [{"position": record.episode.goal_position.tolist(), "radius": 3.0}]
        assert [s["action"] for s in episode["info"]["subtasks"]] == [s.action for s in record.subtasks]
        truth = gt[str(episode["episode_id"])]
        assert len(truth["locations"]) == len(truth["actions"]) + 1 and truth["actions"][-1] == 0
        end = np.array(truth["locations"][-1])
        assert np.linalg.norm(end[[0, 2]] - record.episode.goal_position[[0, 2]]) <= 1.0
    assert run_command("export", ["vlnce", str(dataset), "--out", str(tmp_path / "r2r")]) == 2  # exists


def test_every_vln_rejection_reason_is_explained_in_help_and_readme(capsys):
    import re

    from a2data.cli import main
    from a2data.vln.chain import VLN_REJECTION_REASONS

    root = Path(__file__).resolve().parents[1]
    source = (root / "a2data" / "vln" / "chain.py").read_text()
    counted = set(re.findall(r'Rejected\("(vln_\w+)"\)', source)) | set(re.findall(r'stats\["(vln_\w+)"\]', source))
    assert counted == set(VLN_REJECTION_REASONS)
    with pytest.raises(SystemExit):
        main(["build", "--help"])
    help_text = " ".join(capsys.readouterr().out.split())
    readme = (root / "README.md").read_text()
    for reason, text in VLN_REJECTION_REASONS.items():
        assert f"{reason} {text}" in help_text and f"| `{reason}` | {text} |" in readme


def test_the_expert_row_scores_one_on_every_sub_task_and_ndtw_one_against_the_ground_truth(dataset):
    """The expert walking the reference path succeeds on every sub-task by construction (it
    walks the chain sub-path by sub-path); nDTW compares against the gt locations, its own
    poses; only SPL is below 1, the reference being longer than the shortest path."""
    from a2train.vln.evaluation import VLNEvalConfig, format_table, vln_eval

    report = vln_eval(VLNEvalConfig(episodes=dataset, rows=("expert",), progress=False))
    row = report["rows"]["expert"]
    assert row["success"] == 1.0 and row["ndtw"] == 1.0 and row["sdtw"] == 1.0 and row["subtask_success"] == 1.0
    assert row["subtask_type_success"] and all(v[0] == 1.0 for v in row["subtask_type_success"].values())
    regions = row["subtask_type_region_success"]  # the same sub-tasks, judged by their action's region rule
    assert set(regions) == set(row["subtask_type_success"])
    assert [v[2] for v in regions.values()] == [v[2] for v in row["subtask_type_success"].values()]
    assert all(0.0 <= v[0] <= 1.0 for v in regions.values()) and row["subtask_region_success"] >= 0.8
    assert all(e["ndtw"] == 1.0 and set(e["subtask_success"]) == {1.0} for e in report["per_episode"]["expert"])
    assert row["spl"] < 1.0 and row["path_over_shortest"] > 1.0
    table = format_table(report)
    assert "± : half-width of the normal 95 % interval" in table and "expert SPL < 1: it walks the reference path" in table


def test_vlnce_export_geodesic_is_start_to_goal_and_gt_actions_replay_at_their_recorded_turn(dataset, records, tmp_path):
    """info.geodesic_distance is the start→goal shortest path (VLN-CE's oracle progress reads
    it), not the reference length; the gt actions assume the turn angle they record (VLN-CE's
    15° by default) and replayed with it end at the goal."""
    from dataclasses import replace

    from a2data.agent import quaternion_to_yaw
    from a2data.paths import PathFinder
    from a2data.sim import replay_actions

    data = open_dataset(dataset)
    for turn in (None, 30.0):
        out = tmp_path / f"turn-{turn}"
        extra = [] if turn is None else ["--turn-deg", str(turn)]
        assert run_command("export", ["vlnce", str(dataset), "--out", str(out), *extra]) == 0
        with gzip.open(out / "val" / "val.json.gz", "rt") as f:
            episodes = json.load(f)["episodes"]
        with gzip.open(out / "val" / "val_gt.json.gz", "rt") as f:
            gt = json.load(f)
        by_key = {(r.episode.scene_id, r.episode.episode_id): r for r in records}
        for episode in episodes:
            record = by_key[episode["info"]["scene"], episode["info"]["episode_index"]]
            navmap = data.scene_maps(record.episode.scene_id).navmap(record.episode.level)
            start, goal = np.array(episode["start_position"]), np.array(episode["goals"][0]["position"])
            geodesic = PathFinder(navmap).geodesic_distance(start[[0, 2]], goal[None, [0, 2]])[0]
            assert math.isclose(episode["info"]["geodesic_distance"], geodesic, rel_tol=1e-9)
            assert episode["info"]["reference_path_length"] == record.episode.geodesic_distance > geodesic
            truth = gt[str(episode["episode_id"])]
            expected_turn = 15.0 if turn is None else turn
            assert truth["turn_angle_deg"] == episode["info"]["turn_angle_deg"] == expected_turn
            agent = replace(data.agent, turn_deg=expected_turn)
            yaw = float(quaternion_to_yaw(np.array(episode["start_rotation"])))
            replayed, _, _ = replay_actions(navmap, start[[0, 2]], yaw, np.array(truth["actions"]), agent)
            assert np.allclose(replayed, truth["locations"])
            assert np.linalg.norm(replayed[-1, [0, 2]] - goal[[0, 2]]) <= 0.2 + 1e-9
            if turn == 30.0:  # the dataset's own expert, as stored
                assert truth["actions"] == record.episode.expert_actions.tolist()


def test_tokens_follow_habitat_tokenize_with_its_keep_list_and_its_033_string():
    """habitat-lab ≤ 0.2 (VLN-CE's 0.1.7) keeps "'s" as a list entry; 0.3.3's keep=("'s") is a
    string whose loop splits before every ' and s."""
    def habitat_033(sentence, keep=("'s"), remove=(",", "?")):  # habitat-lab 0.3.3 datasets/utils.py
        import re
        sentence = sentence.lower()
        for token in keep:
            sentence = sentence.replace(token, " " + token)
        for token in remove:
            sentence = sentence.replace(token, "")
        return [t.strip() for t in re.compile(r"([^\w-]+)").split(sentence) if len(t.strip()) > 0]

    text = "Go past the stairs, then stop at Sam's desk?"
    assert tokenize(text, keep="'s") == habitat_033(text)
    assert "pa" in habitat_033(text) and tokenize(text)[:4] == ["go", "past", "the", "stairs"]


def test_the_expert_at_finer_turns_keeps_its_detour_angle_and_has_fallbacks():
    """At 15° two detour turns reach only 30° (the 30° expert's reach 60°): the re-walk gets
    four; other look-aheads, then a looser tolerance, only when the one before gets stuck."""
    from a2data.expert import ExpertConfig
    from a2data.vln.vlnce import turn_variants

    variants = turn_variants(ExpertConfig(), 30.0, 15.0)
    assert variants[0] == ExpertConfig(detour_turns=4)
    assert [v.lookahead for v in variants[1:3]] == [0.25, 1.0] and all(v.detour_turns == 4 for v in variants)
    assert variants[-1].goal_tolerance == 2 * ExpertConfig().goal_tolerance
    assert turn_variants(ExpertConfig(), 30.0, 45.0)[0].detour_turns == 2


def test_vlnce_export_overwrite_keeps_the_users_files(dataset, tmp_path, capsys):
    out = tmp_path / "r2r"
    assert run_command("export", ["vlnce", str(dataset), "--out", str(out)]) == 0
    (out / "val" / "notes.txt").write_text("mine")
    assert run_command("export", ["vlnce", str(dataset), "--out", str(out), "--overwrite"]) == 0
    assert (out / "val" / "notes.txt").read_text() == "mine" and (out / "val" / "val.json.gz").exists()
    other = tmp_path / "other"
    glb = next((out / "scenes").glob("*.glb"))
    (other / "scenes").mkdir(parents=True)
    (other / "scenes" / glb.name).write_text("mine")
    assert run_command("export", ["vlnce", str(dataset), "--out", str(other)]) == 2
    assert (other / "scenes" / glb.name).read_text() == "mine" and not (other / "val").exists()

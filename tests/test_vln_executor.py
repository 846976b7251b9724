"""The action-aware executor (STOP, m_s, m_e with scripted navigators), the VLN metrics
against hand computations, and ``a2train vln-eval`` end to end."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from navgrids import empty_room, navmap_from_grid

from a2data.agent import MOVE_FORWARD, STOP, TURN_LEFT
from a2data.sim import Simulator
from a2train.vln.executor import END_MAX_STEPS, END_STOP, END_SUBTASK_STEPS, ActionAwareAgent, ScriptedNavigator
from a2train.vln.metrics import csr, densify, dtw, episode_metrics, ndtw


@pytest.fixture()
def sim():
    return Simulator(navmap_from_grid(empty_room(200, 200)))


def test_executor_moves_on_at_stop_and_at_m_s_and_stops_at_m_e(sim):
    goto = ScriptedNavigator([[MOVE_FORWARD] * 3, [MOVE_FORWARD] * 50])
    exit_ = ScriptedNavigator([[TURN_LEFT, MOVE_FORWARD]])
    agent = ActionAwareAgent({"goTo": goto, "exit": exit_}, max_subtask_steps=10, max_steps=500)
    start = np.array([5.0, 0.0, 5.0])
    goal = np.zeros(4)
    traj = agent.run(sim, start, 0.0, ["goTo", "exit", "goPast"], [goal] * 3)
    # goTo: 3 moves + STOP; exit: turn, move, STOP; goPast falls back to goTo's second script, cut at m_s = 10
    assert traj.subtask_of_step == [0] * 4 + [1] * 3 + [2] * 10
    assert [why for _, why in traj.ends] == [END_STOP, END_STOP, END_SUBTASK_STEPS]
    assert not traj.stopped and len(traj.actions) == 17  # m_s cut the last sub-task: no STOP
    segments = traj.segments()
    assert len(segments) == 3 and all(np.array_equal(a[-1], b[0]) for a, b in zip(segments, segments[1:]))
    assert math.isclose(np.linalg.norm(segments[0][-1] - segments[0][0]), 0.75)
    # m_e ends the episode mid-sub-task; the instruction is not finished
    agent = ActionAwareAgent({"goTo": ScriptedNavigator([[MOVE_FORWARD] * 100] * 3)}, max_subtask_steps=100, max_steps=120)
    traj = agent.run(sim, start, 0.0, ["goTo", "goTo", "goTo"], [goal] * 3)
    assert len(traj.actions) == 120 and not traj.stopped
    assert [why for _, why in traj.ends] == [END_SUBTASK_STEPS, END_MAX_STEPS]


def test_executor_needs_its_fallback():
    with pytest.raises(ValueError, match="fallback"):
        ActionAwareAgent({"exit": ScriptedNavigator([])})


def test_metrics_equal_hand_computations():
    ref = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    assert ndtw(ref, ref) == 1.0 and dtw(ref, ref) == 0.0
    # a trajectory 1 m to the side of every point: DTW = 3 · 1, nDTW = exp(−3 / (3 · 3))
    side = ref + [0.0, 1.0]
    assert math.isclose(dtw(side, ref), 3.0) and math.isclose(ndtw(side, ref), math.exp(-1 / 3))
    assert np.allclose(densify(ref, 0.5)[:, 0], [0, 0.5, 1, 1.5, 2])
    # straight walk 0 → 4 m along x, goal at 4 m, shortest 4 m, reference the same line
    positions = np.column_stack([np.arange(0, 4.25, 0.25), np.zeros(17)])
    distances = 4.0 - positions[:, 0]
    m = episode_metrics(positions, distances, True, 4.0, positions, [0.2, 2.0], 2)
    assert (m.success, m.spl, m.navigation_error, m.oracle_success, m.ndtw, m.sdtw) == (1.0, 1.0, 0.0, 1.0, 1.0, 1.0)
    assert m.subtask_success == (1.0, 0.0) and m.steps == 16
    # stopping 3.5 m short: no success, but passing within 3 m earlier is an oracle success
    back = np.vstack([positions, positions[::-1][1:15]])
    m = episode_metrics(back, 4.0 - back[:, 0], True, 4.0, positions, [], 3)
    assert m.success == 0.0 and m.spl == 0.0 and m.oracle_success == 1.0 and math.isclose(m.navigation_error, 3.5)
    assert m.subtask_success == (0.0, 0.0, 0.0)
    # the step limit: within 3 m but not stopped is no success (VLN-CE needs STOP)
    assert episode_metrics(positions, distances, False, 4.0, positions, [], 1).success == 0.0
    # longer path than the shortest: SPL = 4 / 8
    detour = np.vstack([positions, positions[::-1][1:], positions[1:]])
    m = episode_metrics(detour, 4.0 - detour[:, 0], True, 4.0, positions, [], 1)
    assert math.isclose(m.spl, 4.0 / 12.0)
    assert csr(0.4, 0.2) == 0.5 and csr(0.3, 0.3) == 1.0 and math.isnan(csr(0.0, 0.0))


def test_an_agent_that_never_stops_has_no_success_even_when_m_s_ends_it_near_the_goal(sim):
    """VLN-CE's success needs the agent's STOP: m_s cutting the last sub-task is not one."""
    turner = ScriptedNavigator([[TURN_LEFT] * 20] * 2)
    agent = ActionAwareAgent({"goTo": turner}, max_subtask_steps=5, max_steps=500)
    traj = agent.run(sim, np.array([5.0, 0.0, 5.0]), 0.0, ["goTo", "goTo"], [np.zeros(4)] * 2)
    assert [why for _, why in traj.ends] == [END_SUBTASK_STEPS, END_SUBTASK_STEPS] and not traj.stopped
    positions = np.asarray(traj.positions)
    m = episode_metrics(positions, np.full(len(positions), 1.0), traj.stopped, 1.0, positions[:1], [0.0, 0.0], 2)
    assert m.success == 0.0 and m.spl == 0.0 and m.oracle_success == 1.0
    # no sub-tasks at all: nothing was run, nothing stopped
    assert not agent.run(sim, np.array([5.0, 0.0, 5.0]), 0.0, [], []).stopped


def test_success_and_oracle_success_are_strictly_inside_the_radius():
    """VLN-CE, habitat and R2R: distance < 3 m (ImageNav's is_success too); 3.0 exactly fails."""
    positions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]])
    m = episode_metrics(positions, np.array([4.0, 3.0]), True, 4.0, positions, [], 0)
    assert m.success == 0.0 and m.oracle_success == 0.0
    m = episode_metrics(positions, np.array([4.0, np.nextafter(3.0, 0.0)]), True, 4.0, positions, [], 0)
    assert m.success == 1.0 and m.oracle_success == 1.0


@pytest.mark.parametrize("what, change, message", [
    ("agent point", lambda a: a.__setitem__(("positions", 1, 0), np.nan), "an agent position is not finite"),
    ("reference point", lambda a: a.__setitem__(("reference", 0, 2), np.nan), "nDTW: a reference point is not finite"),
    ("distance", lambda a: a.__setitem__(("distances", 0), np.nan), "a distance to the goal is not finite"),
    ("shortest", lambda a: a.__setitem__(("shortest",), np.nan), "the shortest start-goal distance is not finite"),
    ("empty reference", lambda a: a.__setitem__(("reference",), np.zeros((0, 3))), "the reference has no points"),
])
def test_bad_numbers_are_an_error_naming_them(what, change, message):
    """Before: nan nDTW, 0.0 nDTW, SPL 1.0, OSR 0 beside success 1, ZeroDivisionError."""
    class Inputs(dict):
        def __setitem__(self, key, value):
            if len(key) == 1:
                super().__setitem__(key[0], value)
            else:
                self[key[0]][key[1:]] = value

    positions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    inputs = Inputs(positions=positions.copy(), distances=np.array([2.0, 1.0, 0.0]), shortest=2.0,
                    reference=positions.copy())
    change(inputs)
    with pytest.raises(ValueError, match=message):
        episode_metrics(inputs["positions"], inputs["distances"], True, inputs["shortest"], inputs["reference"], [], 0)


def test_densify_never_repeats_its_last_point():
    """np.arange(0, 2.1, 0.3) ends at 2.1 itself: the end was appended a second time."""
    for length, step in ((2.1, 0.3), (0.3, 0.1), (0.75, 0.25), (1.0, 0.3)):
        points = densify(np.array([[0.0, 0.0], [length, 0.0]]), step)
        assert np.all(np.diff(points[:, 0]) > 0) and points[-1, 0] == length, (length, step, points[:, 0])


def test_vln_eval_cli_rows(tmp_path, capsys):
    import torch

    from dataset_fixtures import build_dataset

    from a2train.checkpoint import save_checkpoint
    from a2train.cli import main
    from a2train.policy import PolicyConfig, ZSONPolicy

    data = build_dataset(tmp_path, ["procedural:3"], ["vln"], 2, shard_size=2)
    torch.manual_seed(0)
    policy = ZSONPolicy(PolicyConfig.small(goal_dim=16, image_size=32))
    ckpt = save_checkpoint(tmp_path / "goto.pt", policy, config={"goal": {"source": "pixels", "pixel_dim": 16}})
    capsys.readouterr()
    argv = ["vln-eval", "--episodes", str(data), "--navigator", f"goTo={ckpt}", "--navigator", f"exit={ckpt}",
            "--m-s", "5", "--m-e", "12", "--no-progress", "--json"]
    assert main(argv) == 0
    report = json.loads(capsys.readouterr().out)
    assert list(report["rows"]) == ["random", "goto", "a2nav", "expert"]
    assert all(r["episodes"] == 2 for r in report["rows"].values())
    assert report["rows"]["expert"]["success"] == 1.0 and report["rows"]["expert"]["ndtw"] > 0.5
    assert all(r["steps"] <= 12 for name, r in report["rows"].items() if name != "expert")
    assert main(argv[:-1] + ["--subtasks", "rules", "--rows", "goto"]) == 0
    assert "goto" in capsys.readouterr().out
    assert main(["vln-eval", "--episodes", str(data), "--rows", "a2nav"]) == 2  # needs a goTo navigator
    assert main(["vln-eval", "--episodes", str(data), "--navigator", "fly=x.pt"]) == 2


def test_vln_view_recording_holds_instruction_and_one_segment_per_subtask(tmp_path, capsys):
    from rerun.chunk import RrdReader

    from dataset_fixtures import build_dataset

    from a2data.reader import open_dataset
    from a2data.vln.record import vln_records
    from a2train.cli import main
    from a2train.vln.view import instruction_markdown

    data = build_dataset(tmp_path, ["procedural:3"], ["vln"], 1, shard_size=1)
    record = vln_records(open_dataset(data))[0]
    out = tmp_path / "ep.rrd"
    assert main(["vln-view", "--episodes", str(data), "--episode", "procedural-3/0", "--save", str(out)]) == 0
    root = "/world/procedural-3/vln/0"
    entities: dict[str, list] = {}
    for chunk in RrdReader(str(out)).store().stream():
        batch = chunk.to_record_batch()
        entities.setdefault(str(chunk.entity_path), []).append((chunk.is_static, batch))
    n = len(record.subtasks)
    assert {f"{root}/trajectory/{k}" for k in range(n)} <= set(entities)
    assert f"{root}/trajectory/{n}" not in entities
    assert all(f"{root}/subtasks/{k}/goal_image" in entities for k in range(n))
    texts = [t for _, b in entities[f"{root}/instruction"] for t in b.column("TextDocument:text").to_pylist()]
    flat = [t if isinstance(t, str) else t[0] for t in texts]
    # one instruction document per sub-task, each with that sub-task in bold
    assert flat == [instruction_markdown(record.instruction, [s.span for s in record.subtasks], k) for k in range(n)]
    assert main(["vln-view", "--episodes", str(data), "--episode", "procedural-3/9", "--save", str(out)]) == 2


def test_vln_eval_text_and_clip_image_goals_with_random_clip_weights(tmp_path, capsys):
    """Plumbing only: random CLIP weights give meaningless goals, but the right shapes."""
    import torch

    from dataset_fixtures import build_dataset

    from a2train.checkpoint import save_checkpoint
    from a2train.cli import main
    from a2train.policy import PolicyConfig, ZSONPolicy

    data = build_dataset(tmp_path, ["procedural:3"], ["vln"], 1, shard_size=1)
    torch.manual_seed(0)
    policy = ZSONPolicy(PolicyConfig.small(goal_dim=384, image_size=32))
    ckpt = save_checkpoint(tmp_path / "goto.pt", policy, config={"goal": {"source": "clip"}})
    capsys.readouterr()
    for goal in ("text", "image"):
        assert main(["vln-eval", "--episodes", str(data), "--navigator", f"goTo={ckpt}", "--goal", goal,
                     "--clip-model", "ViT-S-32", "--clip-pretrained", "none", "--rows", "a2nav", "--m-s", "3",
                     "--m-e", "8", "--no-progress", "--json"]) == 0
        report = json.loads(capsys.readouterr().out)
        assert report["config"]["goal"] == goal and report["rows"]["a2nav"]["steps"] <= 8


def test_vln_eval_runs_learned_goal_navigators_on_goal_images(tmp_path, capsys):
    """A navigator that encodes goal images itself gets each sub-task's goal image (uint8,
    at its view size); text goals are refused for it."""
    import torch

    from dataset_fixtures import build_dataset

    from a2train.checkpoint import save_checkpoint
    from a2train.cli import main
    from a2train.goals import GoalKind, GoalSpec
    from a2train.policy import PolicyConfig, ZSONPolicy, goal_overrides

    data = build_dataset(tmp_path, ["procedural:3"], ["vln"], 2, shard_size=2)
    torch.manual_seed(0)
    seen = []
    ckpts = {}
    for encoder in ("siamese", "early_fusion"):
        policy = ZSONPolicy(PolicyConfig.small(image_size=32, **goal_overrides(GoalSpec(GoalKind.IMAGE), encoder)))
        ckpts[encoder] = save_checkpoint(tmp_path / f"{encoder}.pt", policy, config={"goal": {"source": "learned"}})
    original = ZSONPolicy.act

    def spy(self, observations, *args, **kwargs):
        seen.append((observations["goal"].dtype, tuple(observations["goal"].shape)))
        return original(self, observations, *args, **kwargs)

    ZSONPolicy.act = spy
    try:
        capsys.readouterr()
        argv = ["vln-eval", "--episodes", str(data), "--navigator", f"goTo={ckpts['siamese']}",
                "--navigator", f"exit={ckpts['early_fusion']}", "--rows", "goto", "a2nav",
                "--m-s", "4", "--m-e", "10", "--no-progress", "--json"]
        assert main(argv) == 0
    finally:
        ZSONPolicy.act = original
    report = json.loads(capsys.readouterr().out)
    assert set(report["rows"]) == {"goto", "a2nav"} and report["rows"]["a2nav"]["episodes"] == 2
    assert seen and all(dtype == torch.uint8 and shape == (1, 32, 32, 3) for dtype, shape in seen)
    assert main(argv[:-1] + ["--goal", "text", "--clip-pretrained", "none"]) == 2
    assert "use --goal image" in capsys.readouterr().err

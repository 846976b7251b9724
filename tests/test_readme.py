"""The README's paths from nothing to evaluated navigators, run as a newcomer runs them:
the Quick start section's block, and the first build command followed by every command
of the training section's first block, each in order, in a fresh folder, each command on
what the ones before it built. The commands are the README's own; only their sizes
shrink, by flags appended to each (argparse keeps the last value of a repeated flag) and
by manifests holding the first houses of the repository's. The training section's other
blocks (the paper's scale: ZSON's checkpoint, GPUs) are parsed, so their flags stay real."""

from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

import pytest

from a2data.cli import build_parser as a2data_parser
from a2data.cli import main as a2data_main
from a2train.cli import build_parser as a2train_parser
from a2train.cli import main as a2train_main

ROOT = Path(__file__).resolve().parents[1]
TRAINING = "## Goal embeddings and training navigators (`a2train`)"
QUICK_START = "## Quick start"
MAINS = {"a2data": a2data_main, "a2train": a2train_main}
SMALL = {
    ("a2data", "build"): ["--episodes-per-scene", "2", "--shard-size", "2", "--workers", "1", "--no-progress"],
    ("a2data", "embed"): ["--clip-model", "ViT-S-32", "--clip-pretrained", "none", "--no-progress"],
    ("a2train", "finetune"): ["--total-steps", "40", "--no-progress"],
    ("a2train", "eval"): ["--episodes", "2"],
    ("a2train", "vln-eval"): ["--limit", "1", "--m-e", "30", "--no-progress"],
}
"""Flags appended to each command: small sizes, random CLIP weights, no progress bars."""
HOUSES_PER_MANIFEST = 2


def bash_blocks(markdown: str, heading: str | None = None) -> list[str]:
    """The ```bash blocks of the section whose heading starts with ``heading`` (None: of the whole text)."""
    if heading is not None:
        start = markdown.index("\n" + heading) + 1 + len(heading)
        following = re.search(r"^## ", markdown[start:], re.M)
        markdown = markdown[start:start + following.start()] if following else markdown[start:]
    return re.findall(r"```bash\n(.*?)```", markdown, re.S)


def commands(block: str) -> list[list[str]]:
    """The commands of a block: continued lines joined, ``&&`` chains split, comments dropped."""
    found = []
    for line in block.replace("\\\n", " ").splitlines():
        command: list[str] = []
        for word in [*shlex.split(line, comments=True), "&&"]:
            if word != "&&":
                command.append(word)
            elif command:
                found.append(command)
                command = []
    return found


README = (ROOT / "README.md").read_text(encoding="utf-8")


def small_manifests(tmp_path: Path, folder: str, houses: dict[str, int]) -> None:
    """``tmp_path/folder/<name>`` holding the first ``houses[name]`` houses of the repository's manifest."""
    for name, count in houses.items():
        lines = [line for line in (ROOT / folder / name).read_text().splitlines() if line and line[0] != "#"]
        (tmp_path / folder).mkdir(parents=True, exist_ok=True)
        (tmp_path / folder / name).write_text("\n".join(lines[:count]) + "\n")


def run_in_order(path: list[list[str]], capsys) -> list[str]:
    """Run each command with its small sizes; their standard outputs."""
    outputs = []
    for command in path:
        program, sub = command[0], command[1]
        assert program in MAINS, f"README command {shlex.join(command)} is neither a2data nor a2train"
        code = MAINS[program]([*command[1:], *SMALL.get((program, sub), [])])
        out, err = capsys.readouterr()
        assert code == 0, f"README command failed: {shlex.join(command)}\n{err}"
        outputs.append(out)
    return outputs


def test_the_quick_start_runs_in_order(tmp_path, monkeypatch, capsys):
    path = commands(bash_blocks(README, QUICK_START)[0])
    assert [c[:2] for c in path].count(["a2data", "build"]) == 11 and path[-1][:2] == ["a2train", "vln-eval"]
    trained = {c[c.index("--action") + 1] for c in path if c[:2] == ["a2train", "finetune"]}
    assert trained == {"goTo", "goPast", "goInto", "goThrough", "exit"}
    small_manifests(tmp_path, "manifests/quick", {"train.txt": 2, "val.txt": 1})
    monkeypatch.chdir(tmp_path)
    outputs = run_in_order(path, capsys)
    for command, out in zip(path, outputs):
        if command[:2] == ["a2train", "finetune"]:
            assert "next: a2train eval --checkpoint " in out
    matrix = outputs[[c[:2] for c in path].index(["a2train", "eval"])].splitlines()
    header = next(i for i, line in enumerate(matrix) if line.startswith("navigator"))
    assert [line.split()[0] for line in matrix[header + 2:header + 9]] == [
        "goTo", "goPast", "goInto", "goThrough", "exit", "random", "expert"]
    table = outputs[-1].splitlines()
    assert [line.split()[0] for line in table[1:4]] == ["goto", "a2nav", "expert"]
    assert (tmp_path / "quick").is_dir() and sorted(p.name for p in tmp_path.iterdir()) == ["manifests", "quick"]


def test_the_training_section_runs_in_order_on_what_the_readme_built(tmp_path, monkeypatch, capsys):
    first_build = next(c for c in commands(bash_blocks(README)[0]) if c[:2] == ["a2data", "build"])
    path = commands(bash_blocks(README, TRAINING)[0])
    assert [c[:2] for c in path if c[0] == "a2train"][-3:] == [["a2train", "eval"]] * 3  # navigator, random, expert
    small_manifests(tmp_path, "manifests", {"train.txt": HOUSES_PER_MANIFEST, "val.txt": HOUSES_PER_MANIFEST})
    monkeypatch.chdir(tmp_path)
    reports = {}
    for command, out in zip([first_build, *path], run_in_order([first_build, *path], capsys)):
        if command[1] == "eval":  # its last line: the metrics per action as JSON
            policy = command[command.index("--policy") + 1] if "--policy" in command else "navigator"
            reports[policy] = json.loads(out.strip().splitlines()[-1])["goInto"]
    assert set(reports) == {"navigator", "random", "expert"}
    assert reports["expert"]["success"] == 1.0 and all(r["episodes"] == 2 for r in reports.values())


@pytest.mark.parametrize("block", range(1, len(bash_blocks(README, TRAINING))))
def test_the_other_training_commands_parse(block):
    for command in commands(bash_blocks(README, TRAINING)[block]):
        if command[0] == "torchrun":
            command = ["a2train", *command[command.index("a2train.cli") + 1:]]
        parser = {"a2data": a2data_parser, "a2train": a2train_parser}[command[0]]()
        parser.parse_args(command[1:])

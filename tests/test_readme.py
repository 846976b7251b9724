"""The README's path from nothing to an evaluated navigator, run as a newcomer runs it:
its first build command, then every command of the training section's first block, in
order, in a fresh folder, each on what the commands before it built. The commands are
the README's own; only their sizes shrink, by flags appended to each (argparse keeps the
last value of a repeated flag) and by manifests holding the first two houses of the
repository's. The section's other blocks (the paper's scale: ZSON's checkpoint, GPUs)
are parsed, so their flags stay real."""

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
MAINS = {"a2data": a2data_main, "a2train": a2train_main}
SMALL = {
    ("a2data", "build"): ["--episodes-per-scene", "2", "--shard-size", "2", "--workers", "1", "--no-progress"],
    ("a2data", "embed"): ["--clip-model", "ViT-S-32", "--clip-pretrained", "none", "--no-progress"],
    ("a2train", "finetune"): ["--total-steps", "40", "--no-progress"],
    ("a2train", "eval"): ["--episodes", "2"],
}
"""Flags appended to each command: small sizes, random CLIP weights, no progress bars."""
HOUSES_PER_MANIFEST = 2


def bash_blocks(markdown: str, heading: str | None = None) -> list[str]:
    """The ```bash blocks of the section under ``heading`` (None: of the whole text)."""
    if heading is not None:
        start = markdown.index(heading) + len(heading)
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


def test_the_training_section_runs_in_order_on_what_the_readme_built(tmp_path, monkeypatch, capsys):
    first_build = next(c for c in commands(bash_blocks(README)[0]) if c[:2] == ["a2data", "build"])
    path = commands(bash_blocks(README, TRAINING)[0])
    assert [c[:2] for c in path if c[0] == "a2train"][-3:] == [["a2train", "eval"]] * 3  # navigator, random, expert
    for name in ("train.txt", "val.txt"):
        houses = [line for line in (ROOT / "manifests" / name).read_text().splitlines() if line and line[0] != "#"]
        (tmp_path / "manifests").mkdir(exist_ok=True)
        (tmp_path / "manifests" / name).write_text("\n".join(houses[:HOUSES_PER_MANIFEST]) + "\n")
    monkeypatch.chdir(tmp_path)
    reports = {}
    for command in [first_build, *path]:
        program, sub = command[0], command[1]
        assert program in MAINS, f"README command {shlex.join(command)} is neither a2data nor a2train"
        code = MAINS[program]([*command[1:], *SMALL.get((program, sub), [])])
        out, err = capsys.readouterr()
        assert code == 0, f"README command failed: {shlex.join(command)}\n{err}"
        if sub == "eval":  # its last line: the metrics per action as JSON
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

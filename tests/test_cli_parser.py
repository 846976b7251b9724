"""The parser both command lines share (a2data/cli/parser.py): a sub-command's typo is
reported with that sub-command's usage and a "did you mean"; abbreviations are errors."""

from __future__ import annotations

import pytest

from a2data.cli import main as a2data_main
from a2data.cli.parser import suggest_flag
from a2train.cli import main as a2train_main


def usage_error(main, argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as exit_info:
        main(argv)
    assert exit_info.value.code == 2
    return capsys.readouterr().err


def test_a_typo_shows_the_sub_command_usage_and_the_flag_meant(capsys):
    err = usage_error(a2data_main, ["build", "--action", "goInto", "--scenes", "m.txt", "--episode-per-scene", "3"], capsys)
    assert err.startswith("usage: a2data build ")
    assert "a2data build: error: unrecognized arguments: --episode-per-scene 3 (did you mean --episodes-per-scene?)" in err
    err = usage_error(a2train_main, ["finetune", "--data", "d", "--action", "goTo", "--total-step", "9"], capsys)
    assert err.startswith("usage: a2train finetune ") and "(did you mean --total-steps?)" in err


def test_abbreviations_are_refused(capsys):
    err = usage_error(a2data_main, ["build", "--action", "goInto", "--scenes", "m.txt", "--episodes-per-scen", "3"], capsys)
    assert "unrecognized arguments: --episodes-per-scen 3 (did you mean --episodes-per-scene?)" in err
    err = usage_error(a2train_main, ["eval", "--data", "d", "--episode", "5"], capsys)
    assert "usage: a2train eval " in err and "(did you mean --episodes?)" in err


def test_a_typo_of_a_required_flag_is_named_beside_the_missing_one(capsys):
    err = usage_error(a2data_main, ["stats", "ds", "--outt", "x"], capsys)
    assert "required: --out; unrecognized arguments: --outt (did you mean --out?)" in err
    err = usage_error(a2data_main, ["--verison"], capsys)
    assert "(did you mean --version?)" in err


def test_several_typos_and_flag_values():
    assert suggest_flag("--shard-sz=3", ["--shard-size", "--seed"]) == "--shard-size"
    assert suggest_flag("--entirely-different", ["--seed", "--out"]) is None


def test_valid_arguments_still_parse():
    from a2data.cli import build_parser

    args = build_parser().parse_args(["build", "--action", "goInto", "--scenes", "m.txt", "--episodes-per-scene=3"])
    assert args.episodes_per_scene == 3


def test_a_mistyped_command_or_choice_gets_the_closest_one(capsys):
    err = usage_error(a2data_main, ["biuld", "--action", "goInto"], capsys)
    assert "invalid choice: 'biuld'" in err and err.rstrip().endswith("(did you mean build?)")
    err = usage_error(a2train_main, ["fintune"], capsys)
    assert err.rstrip().endswith("(did you mean finetune?)")
    err = usage_error(a2data_main, ["zzzz"], capsys)
    assert "invalid choice" in err and "did you mean" not in err


def test_a_command_line_imports_only_its_own_command_module():
    """``a2data build …`` imports the build command's module, not Rerun's viewer or CLIP's
    embedder; ``a2data --help`` none of them (each costs a second or more)."""
    import subprocess
    import sys

    script = ("import sys\nfrom a2data.cli import main\n"
              "try:\n    main(sys.argv[1:])\nexcept SystemExit:\n    pass\n"
              "print('modules:', *sorted(m for m in sys.modules if m.startswith('a2data.cli.')))")

    def command_modules(*argv: str) -> set[str]:
        out = subprocess.run([sys.executable, "-c", script, *argv], capture_output=True, text=True, check=True).stdout
        return set(out.splitlines()[-1].split()[1:])

    assert command_modules("build", "--help") == {"a2data.cli.build", "a2data.cli.parser", "a2data.cli.roomlabels"}
    assert command_modules("--help") == {"a2data.cli.parser"}
    assert command_modules("view", "--help") == {"a2data.cli.view", "a2data.cli.parser"}

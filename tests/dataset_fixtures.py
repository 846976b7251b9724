"""Small datasets built through the real CLI, for tests of the commands that read them."""

from __future__ import annotations

from pathlib import Path

from a2data.cli import main


def build_dataset(tmp: Path, scenes, actions, episodes: int, shard_size: int = 2, manifest_name: str = "train.txt",
                  extra: tuple[str, ...] = ()) -> Path:
    """``a2data build`` of each action over ``scenes`` (URIs) into ``tmp/ds``, one worker;
    ``extra`` are further build flags."""
    manifest = tmp / manifest_name
    manifest.write_text("\n".join(scenes) + "\n")
    out = tmp / "ds"
    for action in actions:
        code = main(["build", "--action", action, "--scenes", str(manifest), "--out", str(out),
                     "--episodes-per-scene", str(episodes), "--shard-size", str(shard_size), "--workers", "1",
                     "--no-progress", *extra])
        assert code == 0, f"build of {action} failed"
    return out


def run_command(name: str, argv: list[str]) -> int:
    """``a2data <name> ...`` through the dispatcher, as the console script runs it."""
    return main([name, *argv])

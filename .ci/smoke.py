"""The newest-releases check: a few minutes of the toolkit's main paths, run in a venv that
installed the project's ranges without the lock (what `pip install a2nav-toolkit` gives
today), so the next upstream release that breaks an API is caught here, by name, before
a user meets it.

Every module imports; every action builds on one generated house and verifies; the
ProcTHOR houses of ``../shared/data/procthor`` load (when that folder is there); the rule
parser reads an R2R file; one evaluation runs on embeddings of a random-weight CLIP. Prints
the versions it ran on, one line per check, and exits 1 if any check failed.
"""

from __future__ import annotations

import contextlib
import importlib
import io
import json
import pkgutil
import sys
import tempfile
import time
import traceback
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PROCTHOR = ROOT.parent / "shared" / "data" / "procthor"
ACTIONS = ("goTo", "goPast", "goInto", "goThrough", "exit")
HOUSE = "procedural:3"


def quiet(function, *args):
    """Run ``function(*args)`` with its output kept; raise with that output if it fails."""
    out = io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(out):
        code = function(*args)
    if code not in (0, None):
        raise RuntimeError(f"exit {code}:\n{out.getvalue()[-3000:]}")
    return out.getvalue()


def check_imports(tmp: Path) -> str:
    import a2data
    import a2train

    names = []
    for package in (a2data, a2train):
        for module in pkgutil.walk_packages(package.__path__, package.__name__ + "."):
            if module.name.endswith(".__main__"):  # runs the command line when imported
                continue
            importlib.import_module(module.name)
            names.append(module.name)
    return f"{len(names)} modules"


def check_builds(tmp: Path) -> str:
    from a2data.cli import main

    manifest = tmp / "train.txt"
    manifest.write_text(HOUSE + "\n")
    for action in ACTIONS:
        quiet(main, ["build", "--action", action, "--scenes", str(manifest), "--out", str(tmp / "ds"),
                     "--episodes-per-scene", "4", "--shard-size", "4", "--workers", "1", "--no-progress"])
    quiet(main, ["verify", str(tmp / "ds")])
    return f"{', '.join(ACTIONS)} on {HOUSE}, verified"


def check_procthor(tmp: Path) -> str:
    from a2data.cli import main

    houses = sorted(PROCTHOR.glob("*.json"))
    if not houses:
        return f"skipped: no {PROCTHOR}"
    for house in houses:
        report = json.loads(quiet(main, ["scene", str(house), "--json"]))
        if not report:
            raise RuntimeError(f"{house}: empty scene report")
    return f"{len(houses)} houses loaded"


def check_parse(tmp: Path) -> str:
    from a2train.cli import main

    r2r = tmp / "R2R_smoke.json"
    r2r.write_text(json.dumps([
        {"path_id": 1, "scan": "s", "instructions": ["Exit the bedroom, walk past the couch and stop at the fridge."]},
        {"path_id": 2, "scan": "s", "instructions": ["Walk down the hallway and into the kitchen."]},
    ]))
    quiet(main, ["parse", "--r2r", str(r2r), "--out", str(tmp / "parsed.jsonl"), "--no-progress"])
    lines = (tmp / "parsed.jsonl").read_text().splitlines()
    if len(lines) != 2:
        raise RuntimeError(f"parsed.jsonl: expected 2 lines, got {len(lines)}")
    return "2 R2R instructions"


def check_eval(tmp: Path) -> str:
    from a2data.cli import main as a2data
    from a2train.cli import main as a2train

    quiet(a2data, ["embed", str(tmp / "ds"), "--clip-model", "ViT-S-32", "--clip-pretrained", "none", "--no-progress"])
    out = quiet(a2train, ["eval", "--policy", "expert", "--data", str(tmp / "ds"), "--split", "train",
                          "--episodes", "2"])
    metrics = json.loads(out.strip().splitlines()[-1])
    return f"expert on goTo: success {metrics['goTo']['success']:.2f}"


CHECKS = (check_imports, check_builds, check_procthor, check_parse, check_eval)


def main() -> int:
    from a2data.provenance import describe, environment

    print(f"newest releases: {describe(environment())}")
    failed = 0
    with tempfile.TemporaryDirectory() as folder:
        for check in CHECKS:
            start = time.perf_counter()
            try:
                what = check(Path(folder))
                print(f"  ok    {check.__name__} ({time.perf_counter() - start:.1f} s): {what}")
            except Exception:  # a check's failure is reported, the others still run
                failed += 1
                print(f"  FAIL  {check.__name__} ({time.perf_counter() - start:.1f} s):")
                print("        " + traceback.format_exc().replace("\n", "\n        "))
    print(f"newest releases: {len(CHECKS) - failed} of {len(CHECKS)} checks ok")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())

"""Every script in ``benchmarks/`` still starts: run with ``--help`` in one child process
(``runpy``, as ``python benchmarks/x.py --help`` runs it), each must print its usage and
exit 0. The benchmarks are run by hand, not by the suite; this keeps a renamed import or a
broken argument parser from waiting there for the next person who runs one."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

DRIVER = r"""
import contextlib, io, json, runpy, sys
from pathlib import Path
results = {}
for path in sorted(Path("benchmarks").glob("*.py")):
    sys.argv = [str(path), "--help"]
    out = io.StringIO()
    try:
        with contextlib.redirect_stdout(out):
            runpy.run_path(str(path), run_name="__main__")
        results[path.name] = "--help returned instead of exiting"
    except SystemExit as stop:
        ok = stop.code in (0, None) and "usage" in out.getvalue().lower()
        results[path.name] = "ok" if ok else f"exit {stop.code}, printed {out.getvalue()[:200]!r}"
    except Exception as error:
        results[path.name] = f"{type(error).__name__}: {error}"
print(json.dumps(results))
"""


def test_every_benchmark_prints_its_usage():
    scripts = sorted(p.name for p in (ROOT / "benchmarks").glob("*.py"))
    assert len(scripts) >= 10
    done = subprocess.run([sys.executable, "-c", DRIVER], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    results = json.loads(done.stdout.strip().splitlines()[-1])
    assert sorted(results) == scripts
    failing = {name: why for name, why in results.items() if why != "ok"}
    assert not failing, failing

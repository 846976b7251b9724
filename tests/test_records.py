"""The in-memory episode record is light to import (its fields are checked in test_shards)."""

from __future__ import annotations

import subprocess
import sys


def test_sampling_and_records_import_without_pyarrow():
    # Sampling makes records in memory; only writing and reading shards needs Arrow.
    code = "import sys, a2data.records, a2data.sampling; print(sorted(m for m in sys.modules if m.startswith('pyarrow')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


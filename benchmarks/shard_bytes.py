"""What another environment changes in a build's bytes: the pinned small build of
``tests/test_shard_hashes.py`` (two generated houses, five actions, 60 episodes), summarised
per shard and column, to compare between two venvs or machines.

    python benchmarks/shard_bytes.py --save here.npz          # in one environment
    python benchmarks/shard_bytes.py --save there.npz         # in another (other versions, CPU)
    python benchmarks/shard_bytes.py --compare here.npz there.npz

``--compare`` prints how many shard files differ, which columns differ in how many shards
(a file can differ with every row equal: pyarrow writes its version into the footer), and
how many goal-image pixels differ. Each ``--save`` also prints the environment it ran in
(:func:`a2data.provenance.environment`).
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import io
import json
import sys
import tempfile
from collections import Counter
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))


def save(out: Path) -> None:
    import cv2
    import pyarrow.parquet as pq

    from a2data.provenance import describe, environment
    from dataset_fixtures import build_dataset
    from test_shard_hashes import ACTIONS, SCENES

    with tempfile.TemporaryDirectory() as tmp, contextlib.redirect_stdout(io.StringIO()):
        dataset = build_dataset(Path(tmp), SCENES, ACTIONS, episodes=6, shard_size=4)
        columns, images = {}, {}
        for file in sorted((dataset / "data").rglob("*.parquet")):
            name = file.relative_to(dataset).as_posix()
            table = pq.read_table(file)
            columns[name] = {"(file)": hashlib.sha256(file.read_bytes()).hexdigest()}
            for column in table.column_names:
                columns[name][column] = hashlib.sha256(repr(table.column(column).to_pylist()).encode()).hexdigest()
            pngs = [cell["bytes"] for cell in table.column("goal_image").to_pylist()]
            images[name] = np.stack([cv2.imdecode(np.frombuffer(p, np.uint8), cv2.IMREAD_UNCHANGED) for p in pngs])
    np.savez_compressed(out, columns=json.dumps(columns), environment=json.dumps(environment()),
                        **{f"image:{k}": v for k, v in images.items()})
    print(f"{out}: {len(columns)} shards; {describe(environment())}")


def compare(a: Path, b: Path) -> None:
    from a2data.provenance import differences

    first, second = np.load(a), np.load(b)
    cols_a, cols_b = json.loads(str(first["columns"])), json.loads(str(second["columns"]))
    env_a, env_b = json.loads(str(first["environment"])), json.loads(str(second["environment"]))
    print(f"environments: {'; '.join(differences(env_a, env_b)) or 'the same'} ({a.name} there, {b.name} here)")
    if set(cols_a) != set(cols_b):
        print(f"different shard sets: {sorted(set(cols_a) ^ set(cols_b))[:5]}")
    shared = sorted(set(cols_a) & set(cols_b))
    files = sum(cols_a[s]["(file)"] != cols_b[s]["(file)"] for s in shared)
    by_column = Counter(c for s in shared for c in cols_a[s] if c != "(file)" and cols_a[s][c] != cols_b[s].get(c))
    print(f"shard files that differ: {files} of {len(shared)}")
    print(f"columns that differ (shards): {dict(by_column) or 'none'}")
    pixels = changed = 0
    for s in shared:
        x, y = first[f"image:{s}"], second[f"image:{s}"]
        if x.shape == y.shape:
            pixels += x.shape[0] * x.shape[1] * x.shape[2]
            changed += int(np.any(x != y, axis=-1).sum())
    print(f"goal-image pixels that differ: {changed} of {pixels} ({100 * changed / max(pixels, 1):.4f} %)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = parser.add_mutually_exclusive_group(required=True)
    group.add_argument("--save", type=Path, metavar="FILE.npz", help="build here and save the summary")
    group.add_argument("--compare", type=Path, nargs=2, metavar=("THERE.npz", "HERE.npz"))
    args = parser.parse_args()
    if args.save:
        save(args.save)
    else:
        compare(*args.compare)


if __name__ == "__main__":
    main()

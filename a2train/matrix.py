"""The cross-action matrix: every navigator on every action's episodes.

``a2train eval --checkpoint goTo=runs/goTo --checkpoint exit=runs/exit ... --data DIR
--split val`` evaluates each named navigator (a checkpoint file, or a run directory
for its newest checkpoint) on the same episodes of every action in the selection —
the first ``episodes`` of each action, as :func:`a2train.evaluate.select_episodes`
picks them — and adds the ``random`` and ``expert`` reference rows. A navigator is
evaluated with the goal source it was trained with (read from its run config)
unless one is given.

Rows are navigators, columns actions; each cell holds the success rate with its 95 %
Wilson score interval, the region success rate (:mod:`a2train.regions`) with its own,
SPL and angle success. :func:`matrix_rows` flattens it for
CSV, :func:`format_matrix` prints it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

from a2data.errors import InputError
from a2data.sampling import ACTIONS
from a2train.checkpoint import checkpoint_file, read_checkpoint
from a2train.evaluate import EvalConfig, evaluate, scene_shelf

#: z of a two-sided 95 % normal interval.
Z95 = 1.959963984540054
#: Names the reference rows take; a navigator may not use them.
REFERENCE_ROWS = ("random", "expert")
#: Goal source of the reference rows (they ignore the goal; this one needs no embeddings).
REFERENCE_GOAL_SOURCE = "learned"
#: Columns of :func:`matrix_rows`.
CSV_COLUMNS = ("navigator", "action", "episodes", "successes", "success", "success_low", "success_high",
               "region_successes", "region_success", "region_success_low", "region_success_high", "spl",
               "angle_success", "soft_spl", "distance_to_goal", "num_steps", "checkpoint", "goal_source")


def action_order(action: str) -> tuple[int, str]:
    """Sort key: the paper's order (goTo, goPast, goInto, goThrough, exit), then others by name."""
    return (ACTIONS.index(action) if action in ACTIONS else len(ACTIONS), action)


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion; (0, 1) when ``n`` is 0.

    >>> [round(v, 3) for v in wilson_interval(8, 20)]
    [0.219, 0.613]
    """
    if n == 0:
        return 0.0, 1.0
    p = successes / n
    denominator = 1 + z * z / n
    centre = (p + z * z / (2 * n)) / denominator
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / denominator
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class Navigator:
    """One row of the matrix."""

    name: str
    """Row label (e.g. the action it was trained on)."""
    checkpoint: Path | None
    """Checkpoint file; None for a reference row."""
    goal_source: str
    """Goal source it is evaluated with."""


def is_named(spec: str) -> bool:
    """Whether a ``--checkpoint`` value is ``NAME=PATH`` (a path that exists is never split at "=")."""
    return "=" in spec and not Path(spec).exists()


def parse_navigators(specs: list[str], goal_source: str | None) -> list[Navigator]:
    """``NAME=PATH`` (or plain ``PATH``, named by its file or folder) → navigators.

    ``goal_source`` None: each one's training goal source (``clip`` when unknown)."""
    navigators, seen = [], set()
    for spec in specs:
        name, _, path = spec.partition("=")
        if not is_named(spec):
            name, path = Path(spec).stem if Path(spec).is_file() else Path(spec).name, spec
        if not name or not path:
            raise InputError(f"--checkpoint {spec!r}: expected NAME=PATH")
        if name in REFERENCE_ROWS:
            raise InputError(f"--checkpoint {spec!r}: {name!r} is the name of a reference row; pick another")
        if name in seen:
            raise InputError(f"--checkpoint {spec!r}: navigator name {name!r} given twice")
        seen.add(name)
        checkpoint = checkpoint_file(path)
        # the weights are only mapped: evaluate reads them, once
        source = goal_source or read_checkpoint(checkpoint, mmap=True).goal_source()
        navigators.append(Navigator(name, checkpoint, source))
    return navigators


def evaluate_matrix(config: EvalConfig, navigators: list[Navigator], references: bool = True,
                    progress: bool = False, reference_goal_source: str | None = None) -> dict:
    """Each navigator (then random and expert) on each action of ``config``'s selection.

    ``reference_goal_source``: what the reference rows' environments give (they read
    neither goal nor view); None: ``pose`` when every navigator is a probe (nothing is
    rendered then), else :data:`REFERENCE_GOAL_SOURCE`.

    Returns ``{"data", "split", "episodes", "actions", "navigators": {name: {"checkpoint",
    "goal_source", "actions": {action: metrics}}}}``; metrics as :func:`a2train.evaluate.evaluate`
    gives them plus ``successes``, ``success_low`` and ``success_high`` (95 % Wilson), and the same
    three for region success (``region_successes``, ``region_success_low``, ``region_success_high``).
    """
    if not navigators and not references:
        raise InputError("nothing to evaluate: no navigator and no reference rows")
    rows = list(navigators)
    if reference_goal_source is None:
        probes = navigators and all(n.goal_source == "pose" for n in navigators)
        reference_goal_source = "pose" if probes else REFERENCE_GOAL_SOURCE
    if references:
        rows += [Navigator(name, None, reference_goal_source) for name in REFERENCE_ROWS]
    matrix = {"data": str(config.data), "split": config.split, "episodes": config.episodes, "actions": [],
              "navigators": {}}
    scenes = scene_shelf(config)  # every row plays the same scenes: load each once
    for i, row in enumerate(rows):
        if progress:
            print(f"a2train eval: [{i + 1}/{len(rows)}] {row.name}", flush=True)
        row_config = replace(config, policy="checkpoint" if row.checkpoint else row.name, checkpoint=row.checkpoint,
                             goal=replace(config.goal, source=row.goal_source))
        report = evaluate(row_config, scenes)
        cells = {}
        for action, metrics in sorted(report["actions"].items(), key=lambda item: action_order(item[0])):
            cells[action] = {**metrics, **success_counts(metrics)}
            if action not in matrix["actions"]:
                matrix["actions"].append(action)
        matrix["navigators"][row.name] = {"checkpoint": str(row.checkpoint) if row.checkpoint else None,
                                          "goal_source": row.goal_source, "actions": cells}
    matrix["actions"].sort(key=action_order)
    return matrix


def success_counts(metrics: dict) -> dict:
    """Counts and 95 % Wilson intervals of point and region success from an action's per-episode metrics."""
    out = {}
    for name in ("success", "region_success"):
        count = int(round(sum(e.get(name, 0.0) for e in metrics["per_episode"])))
        low, high = wilson_interval(count, metrics["episodes"])
        prefix = name.removesuffix("success")
        out.update({f"{prefix}successes": count, f"{name}_low": low, f"{name}_high": high})
    return out


def matrix_rows(matrix: dict) -> list[dict]:
    """One flat dict per (navigator, action), keys :data:`CSV_COLUMNS`."""
    out = []
    for name, row in matrix["navigators"].items():
        for action, m in row["actions"].items():
            out.append({"navigator": name, "action": action, "checkpoint": row["checkpoint"] or "",
                        "goal_source": row["goal_source"], **{k: m[k] for k in CSV_COLUMNS if k in m}})
    return out


def format_matrix(matrix: dict) -> str:
    """Plain-text table: a row per navigator, a column per action; cells
    ``SR [95 % interval] regionSR [95 % interval] SPL softSPL angleSR``."""
    actions = matrix["actions"]
    width = 49
    names = list(matrix["navigators"])
    first = max([len("navigator"), *map(len, names)])
    header = f"{'navigator':<{first}} " + " ".join(f"{a:^{width}}" for a in actions)
    sub = f"{'':<{first}} " + " ".join(f"{'SR [95% CI]':<15} {'regionSR [CI]':<15} {'SPL':>5} {'sSPL':>5} {'aSR':>5}".ljust(width)
                                        for _ in actions)
    lines = [header, sub]
    for name in names:
        cells = []
        for action in actions:
            m = matrix["navigators"][name]["actions"].get(action)
            if m is None:
                cells.append(f"{'-':^{width}}")
                continue
            sr = f"{m['success']:.2f} [{m['success_low']:.2f},{m['success_high']:.2f}]"
            region = (f"{m['region_success']:.2f} [{m['region_success_low']:.2f},{m['region_success_high']:.2f}]"
                      if "region_success_low" in m else "-")
            cells.append(f"{sr:<15} {region:<15} {m['spl']:>5.2f} {m['soft_spl']:>5.2f} {m['angle_success']:>5.2f}".ljust(width))
        lines.append(f"{name:<{first}} " + " ".join(cells))
    counts = sorted({m["episodes"] for row in matrix["navigators"].values() for m in row["actions"].values()})
    split = f", split {matrix['split']}" if matrix["split"] else ""
    lines.append(f"({'/'.join(map(str, counts))} episodes per action{split}; SR and region SR with their 95 % Wilson "
                 f"intervals, SPL, soft SPL, angle SR)")
    return "\n".join(lines)

"""Rooms inferred from geometry (a2data.rooms) against the generator's rooms and doors.

    python benchmarks/rooms.py [--procthor ../shared/data/procthor/*.json]

Houses are generated from seeds 1000+ (outside the manifests, which use 0-39 and
100-109). The method's parameters were tuned on seeds 1000-1024 only; 1025-1049 are
held out and printed apart, beside all 50.

Rooms are matched one-to-one to the true rooms by the Hungarian method on IoU.
IoU is measured on the level's grid in two ways: over navigable cells (the cells an
agent can stand on, which goInto / exit sample and entrances are found on; a room's
cells are the navigable cells its floor polygon covers, the same rule the episode
samplers use) and over all cells the floor polygons cover (floor area).
Over-segmentation: extra inferred rooms whose cells lie mostly in one true room;
under-segmentation: true rooms whose cells lie mostly in an inferred room that holds
most of another true room too. Entrances of the inferred rooms are renamed to their
matched true room (unmatched ones keep no name, so they count as false) and matched
to the generator's doors exactly as benchmarks/entrances.py does (same side, within
0.5 m).

Real-layout houses (``layout=real``: closets, walk-in wardrobes, en-suite bathrooms
opening onto two rooms, pantries, WCs, doors side by side and in corners, L/T
hallways) are generated from seeds 3000+: tuning 3000-3024, held out 3025-3049. Small
rooms (< 2 m² on centrelines) are counted apart: matched at IoU >= 0.5 or not.

Main houses have no open-plan openings (``open_plan=0``: every opening is a framed
door). Open-plan houses (``open_plan=1``) are reported apart, with and without the
header cue: the generator's open-plan openings keep a 0.3 m header, which the method
cuts at; without headers (as in many real open-plan homes) no wall says where a room
ends and the method keeps such rooms as one.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import linear_sum_assignment

from a2data.entrances import EntranceConfig, find_entrances, match_doors, region_mask
from a2data.navmap import build_navmaps
from a2data.polygons import signed_area
from a2data.rooms import RoomConfig, infer_rooms
from a2data.scenes import load_scene

TUNING = range(1000, 1025)
HELD_OUT = range(1025, 1050)
REAL_TUNING = range(3000, 3025)
REAL_HELD_OUT = range(3025, 3050)
SMALL_ROOM = 2.0
"""True rooms of less floor area (m², on centrelines) are small rooms (closets, pantries, WCs)."""


def _masks(regions, navmaps, navigable_only: bool):
    by_level = {m.level: m for m in navmaps}
    masks = []
    for region in regions:
        navmap = by_level[region.level]
        mask = region_mask(region, navmap, True)
        masks.append((region.level, mask & navmap.navigable if navigable_only else mask))
    return masks


def _iou_matrix(true_masks, found_masks) -> np.ndarray:
    iou = np.zeros((len(true_masks), len(found_masks)))
    for i, (lt, a) in enumerate(true_masks):
        for j, (lf, b) in enumerate(found_masks):
            if lt == lf:
                union = np.count_nonzero(a | b)
                iou[i, j] = np.count_nonzero(a & b) / union if union else 0.0
    return iou


def _majority(true_masks, found_masks) -> tuple[int, int]:
    """(over, under) segmentation counts from majority ownership of navigable cells."""
    inter = np.array([[np.count_nonzero(a & b) if lt == lf else 0 for lf, b in found_masks] for lt, a in true_masks])
    if inter.size == 0:
        return 0, 0
    found_owner = np.argmax(inter, axis=0)  # true room holding most of each inferred room
    true_owner = np.argmax(inter, axis=1)  # inferred room holding most of each true room
    found_has = inter.max(axis=0) > 0
    true_has = inter.max(axis=1) > 0
    over = sum(max(0, int(np.sum(found_owner[found_has] == t)) - 1) for t in range(len(true_masks)))
    under = sum(max(0, int(np.sum(true_owner[true_has] == f)) - 1) for f in range(len(found_masks)))
    return over, under


@dataclasses.dataclass
class Tally:
    houses: int = 0
    true_rooms: int = 0
    found_rooms: int = 0
    matched_iou: list = dataclasses.field(default_factory=list)
    matched_area_iou: list = dataclasses.field(default_factory=list)
    matched_half: int = 0
    small_rooms: int = 0
    small_matched: int = 0
    over: int = 0
    under: int = 0
    doors: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(4, np.int64))
    truth_doors: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(4, np.int64))
    seconds: list = dataclasses.field(default_factory=list)

    def add(self, other: "Tally") -> None:
        for f in dataclasses.fields(self):
            setattr(self, f.name, getattr(self, f.name) + getattr(other, f.name))


def evaluate(scene, config: RoomConfig, doors=None) -> Tally:
    """Figures of one scene (its regions are the truth; ``doors`` default to its doors)."""
    doors = scene.doors if doors is None else doors
    navmaps = build_navmaps(scene)
    started = time.perf_counter()
    found = infer_rooms(scene, navmaps, config)
    seconds = time.perf_counter() - started
    truth = [r for r in scene.regions if any(m.level == r.level for m in navmaps)]
    true_nav, found_nav = _masks(truth, navmaps, True), _masks(found, navmaps, True)
    iou = _iou_matrix(true_nav, found_nav)
    area_iou = _iou_matrix(_masks(truth, navmaps, False), _masks(found, navmaps, False))
    rows, cols = linear_sum_assignment(-iou) if iou.size else (np.zeros(0, int), np.zeros(0, int))
    keep = iou[rows, cols] > 0
    rows, cols = rows[keep], cols[keep]
    tally = Tally(houses=1, true_rooms=len(truth), found_rooms=len(found), seconds=[seconds])
    tally.matched_iou = iou[rows, cols].tolist()
    tally.matched_area_iou = area_iou[rows, cols].tolist()
    tally.matched_half = int(np.sum(iou[rows, cols] >= 0.5))
    small = [i for i, r in enumerate(truth) if r.floor_polygon is not None and signed_area(r.floor_polygon) < SMALL_ROOM]
    good = {i for i, j in zip(rows, cols) if iou[i, j] >= 0.5}
    tally.small_rooms, tally.small_matched = len(small), sum(i in good for i in small)
    tally.over, tally.under = _majority(true_nav, found_nav)
    name = {found[j].id: truth[i].id for i, j in zip(rows, cols) if iou[i, j] >= 0.5}
    entrances = find_entrances(scene, navmaps, EntranceConfig(), regions=found)
    renamed = [dataclasses.replace(e, region_id=name.get(e.region_id, -1 - e.region_id)) for e in entrances]
    tally.doors = np.array(match_doors(renamed, doors))
    tally.truth_doors = np.array(match_doors(find_entrances(scene, navmaps, EntranceConfig()), doors))
    return tally


def report(title: str, t: Tally) -> None:
    f, d, m, e = t.doors
    tf, td, tm, te = t.truth_doors
    iou = np.mean(t.matched_iou) if t.matched_iou else 0.0
    area = np.mean(t.matched_area_iou) if t.matched_area_iou else 0.0
    print(f"{title}")
    print(f"  houses {t.houses}, true rooms {t.true_rooms}, inferred rooms {t.found_rooms}")
    print(f"  mean IoU of matched rooms: navigable cells {iou:.3f}, floor area {area:.3f} (target >= 0.85)")
    print(f"  true rooms matched at IoU >= 0.5: {t.matched_half}/{t.true_rooms} = {t.matched_half / max(t.true_rooms, 1):.3f} "
          f"(target >= 0.90)")
    if t.small_rooms:
        print(f"  small rooms (< {SMALL_ROOM:g} m²) matched at IoU >= 0.5: {t.small_matched}/{t.small_rooms} = "
              f"{t.small_matched / t.small_rooms:.3f} (target >= 0.90)")
    print(f"  over-segmentation: {t.over} extra rooms; under-segmentation: {t.under} rooms merged into another")
    print(f"  entrances of inferred rooms vs doors: recall {f}/{d} = {f / max(d, 1):.3f}, "
          f"precision {m}/{e} = {m / max(e, 1):.3f} (targets >= 0.90 / 0.90)")
    print(f"  (entrances of the true rooms: recall {tf / max(td, 1):.3f}, precision {tm / max(te, 1):.3f})")


def run_houses(seeds, options: str, config: RoomConfig) -> dict[int, Tally]:
    return {seed: evaluate(load_scene(f"procedural:{seed}{options}"), config) for seed in seeds}


def total(tallies) -> Tally:
    out = Tally()
    for t in tallies:
        out.add(t)
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--procthor", nargs="*", type=Path, default=[], help="ProcTHOR house JSON files")
    parser.add_argument("--open-plan-houses", type=int, default=25, help="open-plan houses (seeds from 1025)")
    parser.add_argument("--real-houses", type=int, default=25, help="held-out real-layout houses (seeds from 3025)")
    parser.add_argument("--speed-houses", type=int, default=10)
    args = parser.parse_args()
    if hasattr(os, "sched_setaffinity"):
        os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})  # one core
    cv2.setNumThreads(1)
    config = RoomConfig()
    print(f"a2data.rooms with {config}")
    main_houses = run_houses(list(TUNING) + list(HELD_OUT), "?open_plan=0", config)
    report(f"tuning houses (seeds {TUNING.start}-{TUNING.stop - 1}, open_plan=0)", total(main_houses[s] for s in TUNING))
    report(f"HELD-OUT houses (seeds {HELD_OUT.start}-{HELD_OUT.stop - 1}, open_plan=0)", total(main_houses[s] for s in HELD_OUT))
    report("all 50 houses (open_plan=0)", total(main_houses.values()))
    worst = sorted(main_houses.items(), key=lambda kv: min(kv[1].matched_iou or [0]))[:5]
    print("  lowest matched IoU: " + ", ".join(f"{s}: {min(t.matched_iou or [0]):.2f}" for s, t in worst))

    real = run_houses(list(REAL_TUNING) + list(REAL_HELD_OUT)[: args.real_houses], "?layout=real", config)
    report(f"real-layout tuning houses (seeds {REAL_TUNING.start}-{REAL_TUNING.stop - 1}, layout=real)",
           total(real[s] for s in REAL_TUNING))
    held = [s for s in REAL_HELD_OUT if s in real]
    report(f"HELD-OUT real-layout houses (seeds {held[0]}-{held[-1]}, layout=real)", total(real[s] for s in held))

    seeds = list(HELD_OUT)[: args.open_plan_houses]
    report(f"open-plan houses (seeds {seeds[0]}-{seeds[-1]}, open_plan=1), headers on",
           total(run_houses(seeds, "?open_plan=1", config).values()))
    no_headers = dataclasses.replace(config, use_headers=False)
    report("open-plan houses (open_plan=1), header cue off (clearance field and jambs only)",
           total(run_houses(seeds, "?open_plan=1", no_headers).values()))
    report("held-out houses (open_plan=0), header cue off (clearance field and jambs only)",
           total(run_houses(HELD_OUT, "?open_plan=0", no_headers).values()))

    if args.procthor:
        tallies = []
        for path in args.procthor:
            scene = load_scene(f"procthor:{path}")
            tallies.append(evaluate(scene, config))
            t = tallies[-1]
            print(f"  {path.stem}: {t.true_rooms} true rooms, {t.found_rooms} inferred, "
                  f"IoU {np.mean(t.matched_iou or [0]):.3f}, doors recall {t.doors[0]}/{t.doors[1]}, "
                  f"precision {t.doors[2]}/{t.doors[3]}")
        report(f"ProcTHOR houses ({len(args.procthor)}), their rooms ignored", total(tallies))
        interior = total(evaluate(s, config, [d for d in s.doors if len(set(d.region_ids)) == 2])
                         for s in (load_scene(f"procthor:{p}") for p in args.procthor))
        f, d, m, e = interior.doors
        print(f"  interior doors only: recall {f}/{d} = {f / max(d, 1):.3f}, precision {m}/{e} = {m / max(e, 1):.3f}")

    timings, cpu = [], []
    for seed in range(TUNING.start, TUNING.start + args.speed_houses):
        scene = load_scene(f"procedural:{seed}?rooms=10")
        navmaps = build_navmaps(scene)
        started, started_cpu = time.perf_counter(), time.process_time()
        infer_rooms(scene, navmaps, config)
        timings.append(time.perf_counter() - started)
        cpu.append(time.process_time() - started_cpu)
    # Wall time counts waiting for the core on a busy machine; process CPU time does not.
    print(f"speed: rooms of a 10-room house from its navigable map (mesh queries included), one core "
          f"(load average {os.getloadavg()[0]:.1f}): wall median {np.median(timings):.3f} s, max {np.max(timings):.3f} s; "
          f"CPU median {np.median(cpu):.3f} s, max {np.max(cpu):.3f} s over {len(timings)} houses (target < 0.2 s)")


if __name__ == "__main__":
    main()

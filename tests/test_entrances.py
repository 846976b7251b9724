import dataclasses

import numpy as np
import pytest

from a2data.entrances import EntranceConfig, find_entrances, match_doors, region_mask
from a2data.errors import InputError
from a2data.navmap import build_navmaps
from a2data.scenes.model import Region
from scenes import two_rooms


def test_doorway_gives_one_entrance_per_side():
    scene = two_rooms()
    navmaps = build_navmaps(scene)
    entrances = find_entrances(scene, navmaps)
    assert sorted(e.region_id for e in entrances) == [0, 1]
    for e in entrances:
        assert np.linalg.norm(e.center[[0, 2]] - [4.0, 1.5]) < 0.1
        assert 0.6 <= e.width <= 1.0
        inward = np.array([-1.0, 0.0]) if e.region_id == 0 else np.array([1.0, 0.0])
        assert e.normal_xz @ inward > 0.99
        assert e.other_region_id == 1 - e.region_id
        assert navmaps[0].navigable[e.cells[:, 0], e.cells[:, 1]].all()
    assert match_doors(entrances, scene.doors) == (2, 2, 2, 2)


def test_box_mode_invents_entrances_where_an_l_shaped_box_overlaps():
    scene = two_rooms()
    # region 0 as an L: its box reaches 1 m into room 1 (x up to 5), its polygon does not
    polygon = [[0, 0], [4, 0], [4, 3], [0, 3]]
    l_region = Region(0, "kitchen", 0, [0, 0, 0], [5, 2.5, 3], polygon)
    scene = dataclasses.replace(scene, regions=(l_region, scene.regions[1]))
    navmaps = build_navmaps(scene)
    by_polygon = find_entrances(scene, navmaps, EntranceConfig(mode="polygon"))
    by_box = find_entrances(scene, navmaps, EntranceConfig(mode="box"))
    assert match_doors(by_polygon, scene.doors)[2:] == (2, 2)
    found, total, matched, count = match_doors(by_box, scene.doors)
    assert matched < count, "the box inside room 1 should add an entrance no door explains"


def test_region_mask_polygon_and_box_agree_for_rectangles():
    scene = two_rooms()
    navmap = build_navmaps(scene)[0]
    region = scene.regions[1]
    a = region_mask(region, navmap, use_polygon=True)
    b = region_mask(region, navmap, use_polygon=False)
    assert (a != b).sum() <= 2 * (a.shape[0] + a.shape[1])  # differ at most on the border


def test_bad_mode():
    with pytest.raises(InputError, match="mode"):
        EntranceConfig(mode="circle")


@pytest.mark.parametrize("seed", [1032, 5, 17])
def test_every_door_of_a_generated_house_is_found_from_both_sides(seed):
    """Seed 1032 has a doorway whose jamb faces lie exactly on cell-centre lines; rays
    grazing such planes once made the doorway look blocked."""
    from a2data.scenes import load_scene

    scene = load_scene(f"procedural:{seed}")
    navmaps = build_navmaps(scene)
    found, doors, matched, count = match_doors(find_entrances(scene, navmaps), scene.doors)
    assert found == doors and matched == count
    assert len(navmaps[0].island_areas) == 1

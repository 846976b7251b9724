"""Rendering throughput: images/s on one core at the agent's 128×128, Embree vs trimesh.

Run: ``python benchmarks/render.py [--scene procedural:0] [--images 256]``.

"Per core": the process pins itself to one CPU (``os.sched_setaffinity``) before
numpy or Embree start. embreex traces rays one at a time on the calling thread, so
ray casting uses one core anyway; pinning also keeps Embree's worker threads (BVH
build, once per scene) and any BLAS threads on that core, so the figures are
honest per-core numbers on a shared machine.

Two figures per line: images per wall-clock second, and images per CPU-second of
this process (``time.process_time``); on a shared machine the second is the one to
trust (the first drops when other processes take the core).

The reference renderer is ``trimesh.ray.ray_triangle.RayMeshIntersector`` (pure
numpy) on exactly the same rays, with colour from the face colours; the benchmark
checks both give the same image before it prints the ratio.
"""

from __future__ import annotations

import os

if hasattr(os, "sched_setaffinity"):
    os.sched_setaffinity(0, {sorted(os.sched_getaffinity(0))[0]})
for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout

import numpy as np  # noqa: E402
import trimesh  # noqa: E402

from a2data.agent import AgentConfig  # noqa: E402
from a2data.render import Renderer, RenderConfig, camera_ray_directions  # noqa: E402
from a2data.scenes.model import Level, Region, Scene  # noqa: E402


#: Depths of the two renderers agree to float32 precision at this tolerance (m).
DEPTH_AGREEMENT = 1e-4


def synthetic_house(rooms: int = 3, room_size: float = 4.0, wall_height: float = 2.7, seed: int = 0) -> Scene:
    """A rooms×rooms grid of rooms with doorways and furniture (boxes, cylinders,
    spheres), flat face colours."""
    rng = np.random.default_rng(seed)
    thickness, door = 0.1, 1.0
    parts, colors, ids = [], [], []

    def add(extents, center, color, object_id=-1, shape="box"):
        at = trimesh.transformations.translation_matrix(center)
        if shape == "cylinder":  # a round table or a lamp: many thin triangles
            mesh = trimesh.creation.cylinder(radius=min(extents[0], extents[2]) / 2, height=extents[1], sections=48)
            mesh.apply_transform(at @ trimesh.transformations.rotation_matrix(np.pi / 2, (1, 0, 0)))
        elif shape == "sphere":
            mesh = trimesh.creation.icosphere(subdivisions=3, radius=min(extents) / 2)
            mesh.apply_transform(at)
        else:
            mesh = trimesh.creation.box(extents, at)
        parts.append(mesh)
        colors.append(np.tile(color, (len(mesh.faces), 1)))
        ids.append(np.full(len(mesh.faces), object_id))

    span = rooms * room_size
    add((span, thickness, span), (span / 2, -thickness / 2, span / 2), (120, 100, 80))
    add((span, thickness, span), (span / 2, wall_height + thickness / 2, span / 2), (230, 230, 230))
    for i in range(rooms + 1):
        c = i * room_size
        for j in range(rooms):
            lo, hi = j * room_size, (j + 1) * room_size
            inner = 0 < i < rooms
            segments = [(lo, (lo + hi - door) / 2), ((lo + hi + door) / 2, hi)] if inner else [(lo, hi)]
            for a, b in segments:
                color = rng.integers(60, 255, 3)
                add((thickness, wall_height, b - a), (c, wall_height / 2, (a + b) / 2), color)
                add((b - a, wall_height, thickness), ((a + b) / 2, wall_height / 2, c), color)
    regions, object_id = [], 0
    for r in range(rooms):
        for q in range(rooms):
            x0, z0 = q * room_size, r * room_size
            regions.append(Region(len(regions), "room", 0, (x0, 0, z0), (x0 + room_size, wall_height, z0 + room_size)))
            for shape in ("box", "box", "box", "cylinder", "cylinder", "sphere"):
                size = rng.uniform(0.4, 1.2, 3)
                x, z = rng.uniform(0.6, room_size - 0.6, 2)
                add(size, (x0 + x, size[1] / 2, z0 + z), rng.integers(30, 255, 3), object_id, shape)
                object_id += 1
    mesh = trimesh.util.concatenate(parts)
    return Scene(
        scene_id="synthetic-house",
        source="benchmark",
        vertices=mesh.vertices,
        faces=mesh.faces,
        face_object_ids=np.concatenate(ids),
        face_colors=np.concatenate(colors),
        regions=tuple(regions),
        levels=(Level(0, 0.0),),
    )


def load_benchmark_scene(uri: str) -> Scene:
    try:
        from a2data.scenes import load_scene

        return load_scene(uri)
    except Exception as error:  # the generator may not exist yet: say so, measure anyway
        print(f"NOTE: could not load {uri!r} ({type(error).__name__}: {error}); using a synthetic 3×3-room house")
        return synthetic_house()


def with_vertex_colors(scene: Scene, rng: np.random.Generator) -> Scene:
    """The scene with per-vertex colours (face colour × a random per-vertex shade), as
    a loader with baked lighting gives; every face then takes the interpolation path."""
    vertices = scene.vertices[scene.faces].reshape(-1, 3)  # unshared corners
    faces = np.arange(len(vertices)).reshape(-1, 3)
    shade = rng.uniform(0.6, 1.0, (len(vertices), 1))
    colors = np.repeat(scene.face_colors, 3, axis=0) * shade
    return Scene(
        scene.scene_id + "+vertex-colors",
        scene.source,
        vertices,
        faces,
        scene.face_object_ids,
        vertex_colors=colors.astype(np.uint8),
        regions=scene.regions,
        levels=scene.levels,
    )


def random_poses(scene: Scene, count: int, rng: np.random.Generator, margin: float = 0.5):
    """Feet positions (count, 3) inside random regions (shrunk by ``margin``) at their
    floor height, and random yaws (count,)."""
    regions = [r for r in scene.regions if np.all(r.aabb_max[[0, 2]] - r.aabb_min[[0, 2]] > 2 * margin)]
    if not regions:
        lo, hi = scene.bounds
        regions = [Region(0, "all", 0, lo, hi)]
    picks = rng.integers(0, len(regions), count)
    lo = np.array([regions[i].aabb_min for i in picks])
    hi = np.array([regions[i].aabb_max for i in picks])
    positions = lo + margin + rng.random((count, 3)) * (hi - lo - 2 * margin)
    positions[:, 1] = lo[:, 1]
    return positions, rng.uniform(-np.pi, np.pi, count)


def trimesh_render(mesh: trimesh.Trimesh, face_colors: np.ndarray, directions_in_camera, pose, background):
    """(H·W, 3) uint8 image and (H·W,) depth of one pose with trimesh's numpy ray tracer."""
    intersector = trimesh.ray.ray_triangle.RayMeshIntersector(mesh)
    directions = directions_in_camera.astype(np.float64) @ pose[:3, :3].T
    origins = np.repeat(pose[None, :3, 3], len(directions), axis=0)
    locations, ray_index, tri_index = intersector.intersects_location(origins, directions, multiple_hits=False)
    rgb = np.tile(np.asarray(background, np.uint8), (len(directions), 1))
    rgb[ray_index] = face_colors[tri_index]
    depth = np.zeros(len(directions), np.float32)
    depth[ray_index] = (locations - origins[ray_index]) @ -pose[:3, 2]
    return rgb, depth


def images_per_second(renderer: Renderer, positions, yaws, batch: int) -> tuple[float, float]:
    """(images per wall-clock second, images per CPU second of this process) rendering
    every pose in batches of ``batch``."""
    renderer.render_agent(positions[:1], yaws[:1])  # warm: BVH, caches
    wall, cpu = time.perf_counter(), time.process_time()
    for start in range(0, len(positions), batch):
        renderer.render_agent(positions[start : start + batch], yaws[start : start + batch])
    return len(positions) / (time.perf_counter() - wall), len(positions) / (time.process_time() - cpu)


def report(rate: tuple[float, float]) -> str:
    return f"{rate[0]:8.1f} images/s wall, {rate[1]:8.1f} images per CPU-second"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--scene", default="procedural:0")
    parser.add_argument("--images", type=int, default=256, help="images per Embree measurement")
    parser.add_argument("--trimesh-images", type=int, default=3)
    args = parser.parse_args()
    print(f"CPU affinity: {sorted(os.sched_getaffinity(0)) if hasattr(os, 'sched_getaffinity') else 'n/a'}")

    scene = load_benchmark_scene(args.scene)
    print(f"scene {scene.scene_id}: {len(scene.faces)} faces, {len(scene.regions)} regions")
    agent = AgentConfig()
    rng = np.random.default_rng(0)
    positions, yaws = random_poses(scene, args.images, rng)

    t0 = time.perf_counter()
    renderer = Renderer(scene, agent, RenderConfig())
    renderer.render_agent(positions[:1], yaws[:1])  # Embree builds its BVH on the first query
    print(f"scene setup + BVH build: {time.perf_counter() - t0:.3f} s")

    size = f"{agent.image_width}×{agent.image_height}"
    rates = {}
    for batch in (1, 32):
        rates[batch] = images_per_second(renderer, positions, yaws, batch)
        print(f"embree  batch {batch:>2}: {report(rates[batch])} ({size})")
    out = renderer.render_agent(positions[:32], yaws[:32])
    print(f"hit fraction: {out.hit.mean():.3f}")
    if scene.face_colors is not None:
        shaded = Renderer(with_vertex_colors(scene, rng), agent)
        rate = images_per_second(shaded, positions, yaws, 32)
        print(f"embree  batch 32: {report(rate)}, same geometry with interpolated vertex colours instead")

    # Reference: trimesh's numpy intersector on identical rays, face colours.
    from a2data.agent import world_from_camera

    mesh = trimesh.Trimesh(scene.vertices.astype(np.float64), scene.faces, process=False)
    try:
        _ = mesh.triangles_tree  # trimesh's r-tree is built once, outside the timing
    except ImportError as error:
        print(f"NOTE: no trimesh reference ({error}); `pip install rtree` for RayMeshIntersector")
        return
    face_colors = scene.face_colors if scene.face_colors is not None else np.full((len(scene.faces), 3), 160, np.uint8)
    directions = camera_ray_directions(agent)
    k = args.trimesh_images
    wall, cpu = time.perf_counter(), time.process_time()
    for i in range(k):
        pose = world_from_camera(positions[i], float(yaws[i]), agent.camera_height)
        rgb, depth = trimesh_render(mesh, face_colors, directions, pose, renderer.config.background)
    trimesh_rate = (k / (time.perf_counter() - wall), k / (time.process_time() - cpu))
    embree = renderer.render_agent(positions[k - 1 : k], yaws[k - 1 : k])
    same_depth = np.mean(np.abs(embree.depth.reshape(-1) - depth) < DEPTH_AGREEMENT)
    print(f"trimesh batch  1: {report(trimesh_rate)} (RayMeshIntersector, same rays)")
    print(f"agreement with trimesh: {same_depth:.4f} of pixels with |Δdepth| < {DEPTH_AGREEMENT} m", end="")
    if scene.vertex_colors is None and scene.face_material is None:
        print(f", {np.mean(np.all(embree.rgb.reshape(-1, 3) == rgb, axis=1)):.4f} same colour")
    else:
        print(" (colours differ by design: the reference uses face colours only)")
    print(
        f"ratio embree/trimesh (CPU time): batch 1 {rates[1][1] / trimesh_rate[1]:.1f}×, "
        f"batch 32 {rates[32][1] / trimesh_rate[1]:.1f}×"
    )

if __name__ == "__main__":
    main()

"""Scene sources. :func:`load_scene` turns any scene URI into a :class:`Scene`."""

from __future__ import annotations

from pathlib import Path

from ..errors import SceneError
from .model import Door, Level, Region, Scene, SceneObject, scenes_equal
from .uri import SceneURI, parse_uri, read_manifest

__all__ = [
    "Door",
    "Level",
    "Region",
    "Scene",
    "SceneObject",
    "SceneURI",
    "load_scene",
    "parse_uri",
    "read_manifest",
    "scene_input_digests",
    "scene_input_files",
    "scenes_equal",
]


def load_scene(uri: str | SceneURI, base: Path | None = None) -> Scene:
    """Load the scene a URI names (see :mod:`a2data.scenes.uri`)."""
    parsed = uri if isinstance(uri, SceneURI) else parse_uri(uri, base=base)
    if parsed.scheme == "procedural":
        from .procedural import load as loader
    elif parsed.scheme == "mesh":
        from .mesh import load as loader
    elif parsed.scheme == "mp3d":
        from .mp3d import load as loader
    elif parsed.scheme == "hm3d":
        from .hm3d import load as loader
    elif parsed.scheme == "procthor":
        from .procthor import load as loader
    else:  # parse_uri only produces the schemes above
        raise AssertionError(parsed.scheme)
    if parsed.scheme != "procedural" and not parsed.path.exists():
        raise SceneError(f"scene {parsed.text!r}: file {parsed.path} does not exist")
    if parsed.region_mode is None:
        return _checked(loader(parsed), parsed)
    from dataclasses import replace

    from ..rooms import with_inferred_rooms

    scene = replace(_checked(loader(parsed.source_uri()), parsed), scene_id=parsed.scene_id, uri=parsed.text)
    return with_inferred_rooms(scene, parsed.region_mode)


MAX_LISTED_PROBLEMS = 5
"""Semantics problems named in one error (the rest are counted)."""


def _checked(scene: Scene, uri: SceneURI) -> Scene:
    """``scene``, or a :class:`SceneError` naming every semantics problem of its source files."""
    from .model import semantics_problems

    problems = semantics_problems(scene)
    if problems:
        more = f" (+{len(problems) - MAX_LISTED_PROBLEMS} more)" if len(problems) > MAX_LISTED_PROBLEMS else ""
        raise SceneError(f"scene {uri.text!r}: " + "; ".join(problems[:MAX_LISTED_PROBLEMS]) + more)
    return scene


def scene_input_files(uri: SceneURI) -> list[Path]:
    """The files a scene is read from (mesh, sidecar, ``.house``, HM3D semantics...), those that
    exist; none for generated houses. A build records their sha256 so ``--resume`` notices an edit."""
    from .mesh import sidecar_path

    path = uri.path
    if uri.scheme == "procedural":
        return []
    files = [path]
    try:
        if uri.scheme == "mesh":
            files.append(sidecar_path(path))
        elif uri.scheme == "hm3d":
            from .hm3d import scene_files

            files += list(scene_files(path).values())
        elif uri.scheme == "mp3d":
            from .mp3d import find_mesh

            files.append(find_mesh(path, uri.options))
    except SceneError:
        pass  # the scene fails to load anyway; its own file is still recorded
    return sorted({f for f in files if f.is_file()})


def scene_input_digests(uri: SceneURI) -> dict[str, str]:
    """Absolute path → sha256 of every file of :func:`scene_input_files`."""
    from ..atomic import sha256_file

    return {str(f.resolve()): sha256_file(f) for f in scene_input_files(uri)}

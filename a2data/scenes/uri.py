"""Scene URIs and manifests.

A scene is named by a URI, the same string a manifest line holds:

- ``procedural:<seed>[?rooms=8&floors=2]`` — a generated house;
- a file path, its source chosen by extension: ``.glb .gltf .ply .obj`` (mesh, with
  an optional ``<stem>.regions.json`` sidecar), ``.house`` (Matterport3D),
  ``.json`` (ProcTHOR house); an HM3D ``<id>.glb`` beside ``<id>.semantic.txt`` is
  read as HM3D;
- or the same with an explicit scheme: ``mesh:``, ``mp3d:``, ``hm3d:``, ``procthor:``.

Options follow ``?`` as ``key=value`` pairs joined by ``&`` (e.g. ``?up=z``). Every
source takes ``regions=infer`` (replace the scene's regions by rooms inferred from its
geometry, :mod:`a2data.rooms`) and ``regions=auto`` (infer them only when the scene has
none); the other options belong to the source.
Manifests: one URI per line, ``#`` starts a comment, blank lines ignored, relative
paths resolved against the manifest's folder (or ``data_root`` when given).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field, replace
from pathlib import Path
from urllib.parse import parse_qsl

from ..errors import InputError

SCHEMES = ("procedural", "mesh", "mp3d", "hm3d", "procthor")
MESH_EXTENSIONS = (".glb", ".gltf", ".ply", ".obj")
EXTENSION_SCHEMES = {**{ext: "mesh" for ext in MESH_EXTENSIONS}, ".house": "mp3d", ".json": "procthor"}
REGIONS_OPTION = "regions"
"""The option every source takes: how regions are obtained (see :data:`REGION_MODES`)."""
REGION_MODES = ("infer", "auto")
"""``infer``: rooms inferred from geometry replace the scene's regions; ``auto``: only
when the scene has none."""


@dataclass(frozen=True)
class SceneURI:
    """A parsed scene URI: ``scheme``, ``target`` (seed or path) and ``options``."""

    scheme: str
    target: str
    options: dict = field(default_factory=dict)
    text: str = ""

    @property
    def path(self) -> Path:
        return Path(self.target)

    @property
    def canonical(self) -> str:
        """The URI with its path resolved: loads the same scene from any working directory.

        >>> parse_uri("procedural:3?rooms=8").canonical
        'procedural:3?rooms=8'
        """
        query = "&".join(f"{k}={v}" for k, v in self.options.items())
        target = self.target if self.scheme == "procedural" else str(Path(self.target).resolve())
        return f"{self.scheme}:{target}" + (f"?{query}" if query else "")

    @property
    def region_mode(self) -> str | None:
        """``infer``, ``auto`` or None (the source's own regions)."""
        return self.options.get(REGIONS_OPTION)

    def source_uri(self) -> SceneURI:
        """The URI less the options every source takes, as the source's loader reads it."""
        options = {k: v for k, v in self.options.items() if k != REGIONS_OPTION}
        return replace(self, options=options)

    @property
    def scene_id(self) -> str:
        """A short, file-name-safe id: ``procedural-3`` or the file stem (plus options)."""
        if self.scheme == "procedural":
            base = f"procedural-{self.target}"
        else:
            name = Path(self.target).name
            for suffix in (".semantic", ".basis"):
                name = name.replace(suffix, "")
            base = name.split(".")[0] if self.scheme != "procthor" else Path(self.target).stem
        extras = [f"{k}{v}" for k, v in sorted(self.options.items()) if k not in ("up",)]
        safe = "-".join([base, *extras]) if extras else base
        return "".join(c if c.isalnum() or c in "-_" else "_" for c in safe)


def parse_uri(text: str, base: Path | None = None) -> SceneURI:
    """Parse a scene URI; relative paths are resolved against ``base``.

    >>> parse_uri("procedural:3?rooms=8").options
    {'rooms': '8'}
    >>> parse_uri("procedural:3").scene_id
    'procedural-3'
    """
    raw = text.strip()
    if not raw:
        raise InputError("empty scene URI")
    body, _, query = raw.partition("?")
    try:
        pairs = parse_qsl(query, keep_blank_values=True, strict_parsing=bool(query))
    except ValueError:
        raise InputError(f"scene URI {raw!r}: options after '?' must be key=value pairs joined by '&'") from None
    repeated = sorted(k for k, n in Counter(k for k, _ in pairs).items() if n > 1)
    if repeated:
        raise InputError(f"scene URI {raw!r}: option {', '.join(map(repr, repeated))} given more than once; give each option once")
    options = dict(pairs)
    mode = options.get(REGIONS_OPTION)
    if mode is not None and mode not in REGION_MODES:
        raise InputError(f"scene URI {raw!r}: option {REGIONS_OPTION}={mode!r}, expected one of {', '.join(REGION_MODES)}")
    scheme, sep, rest = body.partition(":")
    # A Windows drive letter or a plain path has no scheme of ours.
    if sep and len(scheme) > 1 and "/" not in scheme:
        if scheme not in SCHEMES:
            raise InputError(
                f"scene URI {raw!r}: unknown scheme {scheme!r}; expected one of {', '.join(SCHEMES)} "
                f"or a file path ending in {', '.join(EXTENSION_SCHEMES)}"
            )
        target = rest
    else:
        scheme, target = "", body
    if scheme == "procedural":
        # ASCII digits only: int() also takes "1_0" (10), "٣" (3) and " 7", which would name
        # the same house as another spelling, or a house nobody wrote down
        if not is_ascii_count(target):
            raise InputError(f"scene URI {raw!r}: procedural seed must be an integer in ASCII digits (0-9), got {target!r}")
        return SceneURI("procedural", str(int(target)), options, raw)
    path = Path(target).expanduser()
    if not path.is_absolute() and base is not None:
        path = base / path
    if not scheme:
        suffix = path.suffix.lower()
        if suffix not in EXTENSION_SCHEMES:
            raise InputError(
                f"scene URI {raw!r}: cannot tell the scene source from {suffix or 'no extension'!r}; "
                f"expected {', '.join(EXTENSION_SCHEMES)} or a scheme ({', '.join(SCHEMES)}:)"
            )
        scheme = EXTENSION_SCHEMES[suffix]
        if scheme == "mesh" and _hm3d_semantic_txt(path).exists():
            scheme = "hm3d"
    return SceneURI(scheme, str(path), options, raw)


def is_ascii_count(text: str) -> bool:
    """Whether ``text`` is a non-negative integer in ASCII digits only (what seeds and counts are).

    >>> is_ascii_count("12"), is_ascii_count("1_0"), is_ascii_count("\u0663"), is_ascii_count("-1")
    (True, False, False, False)
    """
    return text.isascii() and text.isdigit()


def read_text_file(path: Path, error=InputError, what: str = "") -> str:
    """A text input's content, strictly UTF-8: a file in another encoding is an ``error``
    naming the file, the line and the byte, never a traceback or silently replaced characters."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as e:
        raise error(f"{what}{path}: cannot read ({e.strerror or e})") from None
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        line = data[: e.start].count(b"\n") + 1
        raise error(f"{what}{path}, line {line}: not UTF-8 text (byte {data[e.start:e.start + 1]!r} at offset {e.start}); "
                    f"save the file as UTF-8") from None


def _hm3d_semantic_txt(path: Path) -> Path:
    stem = path.name.split(".")[0]
    return path.with_name(f"{stem}.semantic.txt")


def read_manifest(path: str | Path, data_root: str | Path | None = None) -> list[SceneURI]:
    """Read a manifest file into parsed URIs (errors name the file and line)."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"manifest {path}: no such file")
    base = Path(data_root) if data_root is not None else path.resolve().parent
    uris: list[SceneURI] = []
    for number, line in enumerate(read_text_file(path, InputError, "manifest ").splitlines(), start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        try:
            uris.append(parse_uri(text, base=base))
        except InputError as error:
            raise InputError(f"manifest {path}, line {number}: {error}") from None
    if not uris:
        raise InputError(f"manifest {path}: no scene URIs (only blank lines or comments)")
    counts = Counter(u.scene_id for u in uris)
    duplicates = sorted(i for i, n in counts.items() if n > 1)
    if duplicates:
        raise InputError(f"manifest {path}: scene ids appear more than once: {', '.join(duplicates)}")
    return uris

"""Where the tool writes: output paths checked before any work, and no write through a link.

Every command that writes checks each output path up front with
:func:`output_file` or :func:`output_folder`: the folder exists or can be made, is a
folder, is writable, and the name returned is the one the tool will really write
(``--png map`` is ``map.png``; ``--png .`` is refused rather than written as a hidden
``.png``). A path that cannot be used is an :class:`~a2data.errors.OutputError` naming
the flag and the path, before an hour of work rather than after it.

Inside a dataset (or an export folder) nothing is written or deleted through a symbolic
link: a dataset someone hands you can carry ``data/goTo/evil -> /home/you``, and
following it would delete or overwrite files outside the dataset. :func:`links_under`
lists such links (``a2data verify`` reports them); :func:`refuse_links` is called before
a build, an embed or an export writes there.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path
from typing import Iterable

from .errors import InputError, OutputError


def links_under(root: Path | str) -> list[Path]:
    """Every symbolic link below ``root`` (``root`` itself not included), sorted; links are
    not followed, so a link to a folder is listed once and its target is not walked.

    >>> links_under("/nonexistent")
    []
    """
    root = Path(root)
    if not root.is_dir():
        return []
    found = []
    for folder, dirs, files in os.walk(root, followlinks=False):
        for name in [*dirs, *files]:
            path = Path(folder) / name
            if path.is_symlink():
                found.append(path)
    return sorted(found)


def refuse_links(root: Path | str, what: str) -> None:
    """:class:`OutputError` naming the first symbolic link below ``root`` (``what``: the folder's role)."""
    links = links_under(root)
    if links:
        first = links[0]
        more = f" (and {len(links) - 1} more)" if len(links) > 1 else ""
        raise OutputError(f"{first}: a symbolic link (to {os.readlink(first)}) inside {what} {root}{more}; a2data "
                          f"does not write or delete through links there: replace it with the real folder or file")


def _writable_folder(folder: Path, flag: str, path: Path) -> None:
    """``folder`` exists (made if missing) as a writable folder, or an :class:`OutputError`."""
    existing = folder
    while not existing.exists() and not existing.is_symlink() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise OutputError(f"{flag} {path}: {existing} is not a folder")
    if not os.access(existing, os.W_OK | os.X_OK):
        raise OutputError(f"{flag} {path}: cannot write in {existing} (permission denied)")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as error:
        raise OutputError(f"{flag} {path}: cannot make the folder {folder} ({error.strerror})") from None


def output_file(path: Path | str, flag: str, suffix: str | None = None, inside: Path | str | None = None) -> Path:
    """The file an option names, checked before any work: its folder exists or is made and is
    writable, the name is not a folder. With ``suffix`` (``".png"``) a name without it gets
    it, as the writer would, and the returned path is the one written. ``inside``: a
    dataset this output must stay out of (writing into its ``data/`` or ``meta/`` is refused).
    """
    path = Path(path)
    if path.name in ("", ".", "..") or str(path).endswith(os.sep):
        raise OutputError(f"{flag} {path}: names a folder, expected a file name" + (f" (e.g. {path / ('out' + suffix)})"
                                                                                    if suffix else ""))
    if suffix is not None and path.suffix.lower() != suffix:
        path = path.with_name(path.name + suffix)
    if path.is_dir():
        raise OutputError(f"{flag} {path}: is a folder, expected a file name")
    if inside is not None:
        refuse_inside_dataset(path, flag, inside)
    _writable_folder(path.parent, flag, path)
    if path.exists() and not os.access(path, os.W_OK):
        raise OutputError(f"{flag} {path}: cannot replace it (permission denied)")
    return path


def output_folder(path: Path | str, flag: str, inside: Path | str | None = None) -> Path:
    """The folder an option names, checked (and made) before any work; see :func:`output_file`."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise OutputError(f"{flag} {path}: exists and is not a folder")
    if inside is not None:
        refuse_inside_dataset(path, flag, inside)
    _writable_folder(path, flag, path)
    if not os.access(path, os.W_OK | os.X_OK):
        raise OutputError(f"{flag} {path}: cannot write in it (permission denied)")
    return path


def refuse_inside_dataset(path: Path | str, flag: str, dataset: Path | str) -> None:
    """:class:`OutputError` when ``path`` lies in the dataset's own ``data/``, ``meta/`` or
    ``embeddings/`` folders (a report or export written there would be taken for dataset files)."""
    from .shards import DATA_DIR, EMBEDDINGS_DIR, META_DIR

    resolved = Path(os.path.realpath(path))
    base = Path(os.path.realpath(dataset))
    for name in (DATA_DIR, META_DIR, EMBEDDINGS_DIR):
        owned = base / name
        if resolved == owned or owned in resolved.parents:
            raise OutputError(f"{flag} {path}: inside the dataset's own {name}/ folder ({owned}); choose a folder "
                              f"outside {dataset}/{name}")


class Staging:
    """A command's output files, written beside their final place (in a hidden folder of
    ``out``) and moved there only once every one is written, so a damaged input found
    half-way, a full disk or Ctrl-C leave what was in ``out`` as it was.

    :meth:`commit` checks every destination before moving anything: a link, something
    that is not a file, or a file of other bytes the command may not replace
    (``replaceable``: what it wrote itself earlier) is refused, naming the file, and
    nothing moves. ``stale`` files (an earlier run's, that this one no longer writes)
    are deleted. Use as a context manager: leaving it discards what was not committed.
    """

    def __init__(self, out: Path | str, dataset: Path | str | None = None, flag: str = "--out", hint: str = ""):
        self.out = output_folder(out, flag, inside=dataset)
        self.flag, self.hint = flag, hint
        self.root = self.out / f".a2data-staging-{os.getpid()}"
        shutil.rmtree(self.root, ignore_errors=True)
        self.files: list[str] = []

    def __enter__(self) -> Staging:
        return self

    def __exit__(self, *exc) -> None:
        self.discard()

    def path(self, relative: str) -> Path:
        """Where the staged copy of ``<out>/<relative>`` goes (for writers that name their own files)."""
        return self.root / relative

    def write(self, relative: str, data: bytes) -> Path:
        """Stage ``data`` as ``<out>/<relative>``; returns the final path."""
        from .atomic import atomic_write

        try:
            atomic_write(self.root / relative, lambda tmp: tmp.write_bytes(data))
        except OSError as error:
            raise OutputError(f"{self.flag} {self.out}: cannot write {relative} ({error.strerror}); nothing there "
                              f"was changed") from None
        return self.add(self.root / relative)

    def add(self, staged: Path | str) -> Path:
        """Record a file a writer put under :meth:`path`; returns its final path."""
        relative = Path(staged).relative_to(self.root).as_posix()
        if relative not in self.files:
            self.files.append(relative)
        return self.out / relative

    def discard(self) -> None:
        shutil.rmtree(self.root, ignore_errors=True)

    def problems(self, replaceable: Iterable[Path] = ()) -> list[str]:
        """Why the staged files cannot be moved into place (empty: they can)."""
        replaceable = {Path(p) for p in replaceable}
        problems = []
        for relative in self.files:
            final = self.out / relative
            for part in [Path(relative), *Path(relative).parents][:-1]:
                if (self.out / part).is_symlink():
                    problems.append(f"{self.out / part} is a symbolic link")
            if final.is_symlink():
                continue
            if final.exists() and not final.is_file():
                problems.append(f"{final} exists and is not a file")
            elif final.is_file() and final not in replaceable and final.read_bytes() != (self.root / relative).read_bytes():
                problems.append(f"{final} exists with other content" + (f"; {self.hint}" if self.hint else ""))
        return sorted(set(problems))

    def commit(self, replaceable: Iterable[Path] = (), stale: Iterable[Path] = ()) -> list[Path]:
        """Move every staged file into place (see the class docstring); returns the final paths."""
        replaceable = list(replaceable)
        problems = self.problems(replaceable)
        if problems:
            self.discard()
            raise InputError(f"{self.flag} {self.out}: nothing was written: " + "; ".join(problems[:5])
                             + (f" (+{len(problems) - 5} more)" if len(problems) > 5 else ""))
        finals = [self.out / r for r in self.files]
        try:
            for path in sorted(set(map(Path, stale)) - set(finals)):
                if path.is_file() and not path.is_symlink():
                    path.unlink()
            for relative, final in zip(self.files, finals):
                final.parent.mkdir(parents=True, exist_ok=True)
                os.replace(self.root / relative, final)
        except OSError as error:
            raise OutputError(f"{self.flag} {self.out}: cannot move the files into place ({error.strerror})") from None
        finally:
            self.discard()
        return finals

"""The bags of a fleet run: found under the inputs, each with the signature a rerun compares."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

from rps_force_monitor.cli.arguments import UsageError

__all__ = ['BagFile', 'find_bags', 'signature']

STORAGE_SUFFIXES = ('.db3', '.mcap')


@dataclasses.dataclass(frozen=True)
class BagFile:
    """A bag found: its resolved path, its size and its modification time."""

    path: Path
    size_bytes: int
    mtime_ns: int


def _is_bag_folder(path: Path) -> bool:
    return path.is_dir() and (path / 'metadata.yaml').is_file()


def _is_storage_file(path: Path) -> bool:
    return path.is_file() and path.suffix in STORAGE_SUFFIXES


def find_bags(inputs: list[Path], *, exclude: Path | None = None) -> list[BagFile]:
    """
    Return every bag under ``inputs``, sorted by path, each once.

    An input is a bag folder (one with ``metadata.yaml``), a bag's storage file (its
    folder, when that holds ``metadata.yaml``, is the bag), a lone ``.db3`` / ``.mcap``
    file, or a folder searched recursively for bag folders (a bag folder is not searched
    further; storage files outside bag folders count as bags). Folders whose names
    start with ``.`` (staging folders among them) and ``exclude`` (the output folder)
    are not searched. Raises :class:`UsageError` for an input that does not exist or a
    folder that holds no bag.
    """
    found: dict[Path, None] = {}
    skip = exclude.resolve() if exclude is not None else None
    for given in inputs:
        if not given.exists():
            raise UsageError(f'input {str(given)!r} does not exist')
        path = given.resolve()
        if _is_storage_file(path) and _is_bag_folder(path.parent):
            path = path.parent
        if _is_bag_folder(path) or _is_storage_file(path):
            found[path] = None
            continue
        if not path.is_dir():
            raise UsageError(f'input {str(given)!r} is neither a bag nor a folder '
                             f'(a bag is a folder with metadata.yaml, or a '
                             f'{" or ".join(STORAGE_SUFFIXES)} file)')
        before = len(found)
        for bag in _search(path, skip):
            found[bag] = None
        if len(found) == before:
            raise UsageError(f'input {str(given)!r} holds no bag (no folder with '
                             f'metadata.yaml, no {" or ".join(STORAGE_SUFFIXES)} file)')
    return [signature(path) for path in sorted(found)]


def _search(folder: Path, skip: Path | None) -> list[Path]:
    bags: list[Path] = []
    for root, dirs, files in os.walk(folder):
        here = Path(root)
        if 'metadata.yaml' in files:
            bags.append(here)
            dirs[:] = []
            continue
        dirs[:] = sorted(d for d in dirs if not d.startswith('.') and (
            skip is None or (here / d).resolve() != skip))
        bags += [here / f for f in sorted(files) if Path(f).suffix in STORAGE_SUFFIXES]
    return bags


def signature(path: Path) -> BagFile:
    """Return a bag's size (every file of a bag folder) and latest modification time, ns."""
    files = [path] if path.is_file() else sorted(p for p in path.iterdir() if p.is_file())
    stats = [p.stat() for p in files]
    return BagFile(path, sum(s.st_size for s in stats),
                   max((s.st_mtime_ns for s in stats), default=0))

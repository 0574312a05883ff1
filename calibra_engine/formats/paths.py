"""Safe dataset-directory walking: bounded depth, symlink-loop detection, relative names."""

from __future__ import annotations

import errno
import os
from pathlib import Path

from calibra_engine.errors import DatasetError

__all__ = ["relative_name", "require_exists", "walk_files"]


def relative_name(path: str | os.PathLike[str], root: str | os.PathLike[str]) -> str:
    """``path`` relative to the dataset ``root`` in POSIX form, for messages.

    Falls back to ``path`` unchanged when it is not under ``root``.
    """
    try:
        return Path(path).relative_to(root).as_posix() or "."
    except ValueError:
        return str(path)


def require_exists(path: str | os.PathLike[str]) -> Path:
    """Return ``path`` as a ``Path``; raise when it cannot be stat'ed.

    Raises
    ------
    DatasetError
        The path does not exist, is a dangling symlink, or is a symlink loop.
    """
    path = Path(path)
    try:
        os.stat(path)
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise DatasetError(
                f"symlink loop: {path} points back to itself (too many levels of symbolic links)",
                path=path,
            ) from err
        if os.path.lexists(path):
            raise DatasetError(
                f"{path} is a symlink to a missing target ({os.readlink(path)})", path=path
            ) from err
        raise DatasetError(f"no such file or directory: {path}", path=path) from err
    return path


def _dir_key(path: str | os.PathLike[str]) -> tuple[int, int]:
    info = os.stat(path)
    return (info.st_dev, info.st_ino)


def _is_dir(entry: os.DirEntry[str], root: Path) -> bool:
    try:
        return entry.is_dir()
    except OSError as err:
        if err.errno == errno.ELOOP:
            raise DatasetError(
                f"symlink loop: {relative_name(entry.path, root)} (under {root}) points back to "
                "itself (too many levels of symbolic links)",
                path=entry.path,
            ) from err
        raise DatasetError(
            f"cannot read {relative_name(entry.path, root)} under {root}: {err.strerror}",
            path=entry.path,
        ) from err


def walk_files(
    start: str | os.PathLike[str],
    *,
    root: str | os.PathLike[str] | None = None,
    max_depth: int | None = None,
) -> list[Path]:
    """Every regular file under ``start``, sorted by path, following directory symlinks.

    A directory symlink that points back to one of its own ancestors (or to ``root``)
    raises instead of recursing forever. Dangling symlinks are skipped. No file is opened.

    Parameters
    ----------
    start : path-like
        Directory to walk.
    root : path-like, optional
        Dataset root the user gave; messages name paths relative to it. Defaults to ``start``.
    max_depth : int, optional
        Deepest directory level to descend into (``start`` itself is level 0, so
        ``max_depth=0`` lists only ``start``'s own files). None: no limit.

    Returns
    -------
    list of Path
        Files in sorted order (sorted by each directory's entry names, depth first).

    Raises
    ------
    DatasetError
        A symlink loop, or a directory that cannot be listed.
    """
    start = Path(start)
    root = start if root is None else Path(root)
    seeds = {_dir_key(start): start}
    if root != start and root.is_dir():
        seeds.setdefault(_dir_key(root), root)
    files: list[Path] = []
    _walk(start, 0, seeds, files, root=root, max_depth=max_depth)
    return files


def _walk(
    directory: Path,
    depth: int,
    ancestors: dict[tuple[int, int], Path],
    files: list[Path],
    *,
    root: Path,
    max_depth: int | None,
) -> None:
    try:
        entries = sorted(os.scandir(directory), key=lambda e: e.name)
    except OSError as err:
        raise DatasetError(
            f"cannot list {relative_name(directory, root)} under {root}: {err.strerror}",
            path=directory,
        ) from err
    for entry in entries:
        if not _is_dir(entry, root):
            if entry.is_file():
                files.append(Path(entry.path))
            continue
        if max_depth is not None and depth >= max_depth:
            continue
        key = _dir_key(entry.path)
        if key in ancestors:
            raise DatasetError(
                f"symlink loop: {relative_name(entry.path, root)} points back to "
                f"{relative_name(ancestors[key], root)} (under {root}); remove the link",
                path=entry.path,
            )
        _walk(
            Path(entry.path),
            depth + 1,
            {**ancestors, key: Path(entry.path)},
            files,
            root=root,
            max_depth=max_depth,
        )

"""Format detection from names on disk, and ``load_dataset``, the one entry point to every adapter.

Detection only lists directories and looks at file names: no dataset file is opened,
and pickles are never loaded.
"""

from __future__ import annotations

import importlib
import os
import sys
from collections import Counter
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

from calibra_engine.errors import DatasetError, FormatNotRecognizedError, OptionError
from calibra_engine.formats.paths import relative_name, require_exists, walk_files

if TYPE_CHECKING:  # the CLI reads FORMATS for --help without importing numpy
    from calibra_engine.batch import EpisodeBatch

__all__ = [
    "CONTROLS",
    "FORMATS",
    "check_control",
    "declared_episode_count",
    "detect_format",
    "load_dataset",
    "with_control",
]

#: What an action can command (``DatasetSource.control``); the CLI's ``--control`` choices.
CONTROLS = ("position", "delta", "velocity")

#: Format name -> (module, loader function); modules are imported only when used.
FORMATS: dict[str, tuple[str, str]] = {
    "lerobot": ("calibra_engine.formats.lerobot.read", "load_lerobot"),
    "hdf5": ("calibra_engine.formats.hdf5", "load_hdf5"),
    "mcap": ("calibra_engine.formats.mcap", "load_mcap"),
    "rlds": ("calibra_engine.formats.rlds", "load_rlds"),
}
_SUFFIX_FORMAT = {".hdf5": "hdf5", ".h5": "hdf5", ".mcap": "mcap"}
_PICKLE_SUFFIXES = (".pkl", ".pickle")
_MAX_DEPTH = 3  # franka_teach_mcap keeps its files at test_recordings/success/*.mcap


def _file_format(path: Path) -> str | None:
    name = path.name.lower()
    if ".tfrecord" in name:
        return "rlds"
    return _SUFFIX_FORMAT.get(path.suffix.lower())


def detect_format(path: str | os.PathLike[str]) -> str:
    """Which adapter reads ``path``: ``"lerobot"``, ``"hdf5"``, ``"mcap"`` or ``"rlds"``.

    Rules: a directory with ``meta/info.json`` is LeRobot; a ``.hdf5``/``.h5`` file or a
    directory of them is HDF5; a ``.mcap`` file or a directory of them is MCAP; a directory
    with ``*.tfrecord*`` shards (RLDS/TFDS, usually beside ``dataset_info.json``) is RLDS.
    Directories are searched up to 3 levels deep; the shallowest level holding data files wins.

    Parameters
    ----------
    path : path-like
        A dataset file or directory.

    Returns
    -------
    str
        One of the keys of ``FORMATS``.

    Raises
    ------
    DatasetError
        The path does not exist, or a symlink loop.
    FormatNotRecognizedError
        Nothing matches (the message lists the top-level entries and file extensions
        found), the files mix formats, or the directory holds only pickles.
    """
    path = require_exists(path)
    if path.is_file():
        return _detect_file(path)
    if (path / "meta" / "info.json").is_file():
        return "lerobot"
    files = walk_files(path, max_depth=_MAX_DEPTH)
    by_depth: dict[int, set[str]] = {}
    for file in files:
        found = _file_format(file)
        if found is not None:
            by_depth.setdefault(len(file.relative_to(path).parts), set()).add(found)
    if by_depth:
        found_formats = by_depth[min(by_depth)]
        if len(found_formats) == 1:
            return found_formats.pop()
        raise FormatNotRecognizedError(
            f"{path} mixes formats ({', '.join(sorted(found_formats))}) at the same level; "
            f"pass format= one of {sorted(FORMATS)}. {_inventory(path, files)}",
            path=path,
        )
    raise FormatNotRecognizedError(_unrecognized_message(path, files), path=path)


def _detect_file(path: Path) -> str:
    found = _file_format(path)
    if found is not None:
        return found
    suffix = path.suffix.lower()
    if suffix in _PICKLE_SUFFIXES:
        raise FormatNotRecognizedError(
            f"{path} is a pickle; calibra never loads pickles (unpickling runs arbitrary code). "
            "Convert it to HDF5 or LeRobot parquet first",
            path=path,
        )
    if suffix == ".parquet" or path.name == "info.json":
        raise FormatNotRecognizedError(
            f"{path} is one file of a dataset; pass the LeRobot dataset root "
            "(the directory holding meta/info.json)",
            path=path,
        )
    raise FormatNotRecognizedError(
        f"cannot tell the format of {path}: expected a .hdf5/.h5, .mcap or .tfrecord file, or a "
        f"dataset directory; found suffix {suffix or '(none)'!r}",
        path=path,
    )


def _unrecognized_message(path: Path, files: list[Path]) -> str:
    suffixes = Counter(f.suffix.lower() for f in files)
    n_pickles = sum(suffixes[s] for s in _PICKLE_SUFFIXES)
    if n_pickles:
        return (
            f"{path} holds {n_pickles} pickle files (*.pkl/*.pickle) and no supported data; "
            "calibra never loads pickles (unpickling runs arbitrary code). Convert them to HDF5 "
            f"or LeRobot parquet first. {_inventory(path, files)}"
        )
    roots = [f.parent.parent for f in files if f.name == "info.json" and f.parent.name == "meta"]
    if roots:
        return (
            f"{path} is not a dataset root, but {relative_name(roots[0], path)}/ holds "
            f"meta/info.json (a LeRobot dataset): pass {roots[0]}. {_inventory(path, files)}"
        )
    parquet = [f for f in files if f.suffix.lower() == ".parquet"]
    if parquet:
        return (
            f"{path} has parquet files ({relative_name(parquet[0], path)}, ...) but "
            "meta/info.json is missing: a LeRobot dataset needs meta/info.json. "
            f"{_inventory(path, files)}"
        )
    return (
        f"no supported dataset in {path}: expected meta/info.json (LeRobot), *.hdf5/*.h5, "
        f"*.mcap or *.tfrecord* files. {_inventory(path, files)}"
    )


def _inventory(path: Path, files: list[Path]) -> str:
    """'Found: top-level entries [...]; files by extension {...}' for error messages."""
    entries = sorted(p.name + ("/" if p.is_dir() else "") for p in path.iterdir())
    shown = entries[:15] + ([f"... {len(entries) - 15} more"] if len(entries) > 15 else [])
    suffixes = Counter(f.suffix.lower() or "(no extension)" for f in files)
    counted = ", ".join(f"{n} {suffix}" for suffix, n in suffixes.most_common(10)) or "none"
    return f"Found top-level entries {shown}; files by extension (3 levels deep): {counted}"


def declared_episode_count(path: str | os.PathLike[str], *, format: str = "auto") -> int | None:
    """The number of episodes a dataset's metadata declares, without reading its data.

    LeRobot's ``meta/info.json`` ``total_episodes``; None for other formats and whenever the
    file is missing, unreadable or holds no such count. Never raises: the load itself
    reports what is wrong with the dataset.
    """
    if format not in ("auto", "lerobot"):
        return None
    from calibra_engine.formats.lerobot.layout import read_info  # the loader imports it next

    try:
        count = read_info(Path(path)).get("total_episodes")
    except DatasetError:
        return None
    return count if isinstance(count, int) and not isinstance(count, bool) else None


def load_dataset(
    path: str | os.PathLike[str],
    *,
    format: str = "auto",
    action_key: str | None = None,
    state_key: str | None = None,
    progress: Callable[[int, int], None] | None = None,
    control: str | None = None,
) -> EpisodeBatch:
    """Load any supported dataset into an EpisodeBatch.

    Parameters
    ----------
    path : path-like
        Dataset file or directory.
    format : {"auto", "lerobot", "hdf5", "mcap", "rlds"}, default="auto"
        ``"auto"`` calls ``detect_format``.
    action_key, state_key : str, optional
        Column / key overrides, passed to the adapter.
    progress : callable (n_done, n_total), optional
        Passed to the adapter (called per file read).
    control : {"position", "delta", "velocity"} or None, default=None
        What the actions command, overriding what the source declares (``source.control``);
        None keeps the declaration (robosuite/robomimic HDF5 declare it, LeRobot does not).

    Returns
    -------
    EpisodeBatch

    Raises
    ------
    OptionError
        ``format`` or ``control`` is not one of the names above.
    DatasetError
        From detection or the adapter.
    """
    if format != "auto" and format not in FORMATS:
        raise OptionError(f"format must be 'auto' or one of {sorted(FORMATS)}; found {format!r}")
    check_control(control)
    chosen = detect_format(path) if format == "auto" else format
    if format != "auto":
        require_exists(path)
    module_name, function_name = FORMATS[chosen]
    loader = getattr(importlib.import_module(module_name), function_name)
    batch = loader(path, action_key=action_key, state_key=state_key, progress=progress)
    _release_arrow_memory()
    return with_control(batch, control)


def check_control(control: str | None) -> None:
    """Raise OptionError unless ``control`` is None or one of :data:`CONTROLS`."""
    if control is not None and control not in CONTROLS:
        raise OptionError(f"control must be one of {', '.join(CONTROLS)}; found {control!r}")


def with_control(batch: EpisodeBatch, control: str | None) -> EpisodeBatch:
    """``batch`` with ``source.control`` set to ``control`` (unchanged when None)."""
    if control is None:
        return batch
    check_control(control)
    return replace(batch, source=replace(batch.source, control=control))


def _release_arrow_memory() -> None:
    """Hand the memory Arrow's allocator kept from reading back to the OS.

    After a parquet read, mimalloc holds several times the bytes still in use (630 MB RSS
    for 106 MB live at 2M steps). Released, that memory is what the audit's own arrays
    reuse: fresh pages cost ~1 ms per MB to fault in on a virtual machine, pages the
    process just gave back almost nothing (a 480 MB array 0.58 s -> 0.06 s).
    """
    arrow = sys.modules.get("pyarrow")  # only when an adapter read with it
    if arrow is not None:
        arrow.default_memory_pool().release_unused()

"""Hugging Face Hub dataset ids (``lerobot/pusht``) resolved to a local LeRobot dataset root.

Every command that takes a dataset resolves it here (``calibra_engine.cli._common``), so an
id works wherever a path does. A path that exists is used as is; an argument that does not
exist and looks like ``org/name`` is looked up, in order, in

1. ``root`` (``--root``): the directory itself when it holds ``meta/info.json``, else
   ``root/<org>/<name>``;
2. the LeRobot cache ``$HF_LEROBOT_HOME/<org>/<name>`` (default ``$HF_HOME/lerobot``,
   ``~/.cache/huggingface/lerobot``), where ``LeRobotDataset`` keeps its downloads;
3. the Hub cache ``$HF_HUB_CACHE/datasets--<org>--<name>/snapshots/<revision>/`` (default
   ``$HF_HOME/hub``): the revision ``refs/main`` names, else the newest snapshot. When
   ``huggingface_hub`` is installed, a snapshot is used only if its cached file listing says
   it is complete (an interrupted download leaves a partial snapshot behind), checked
   without the network.

Otherwise it downloads ``meta/`` and ``data/`` only (never ``videos/``) with
``huggingface_hub.snapshot_download`` (imported lazily, extra ``calibra[hub]``; ``HF_ENDPOINT``
selects the server). That call lists the repository (``/api/datasets/<id>/revision/main``,
``/tree/<commit>``), then fetches each file with a ``HEAD`` (``X-Repo-Commit``, ``ETag``,
``Content-Length``) and a ``GET`` of ``/datasets/<id>/resolve/<commit>/<file>``. A transfer
cut short is resumed by ``huggingface_hub`` within the same call with a ``Range`` request
from the last 10 MiB chunk it wrote (a few retries); if it still fails, a ``DatasetError``
(exit 2) says so, and the next run fetches only the files still missing (the completed ones
stay in the cache). Both are tested against a local stand-in server (tests/hub_server.py).
Offline (``HF_HUB_OFFLINE=1`` or ``download=False``) a missing or
incomplete copy is a ``DatasetError`` that lists every directory it looked in.
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from calibra_engine.errors import DatasetError, MissingDependencyError

__all__ = [
    "HubLookup",
    "cached_snapshot_problem",
    "download_hub_dataset",
    "find_local",
    "is_hub_id",
    "resolve_dataset_path",
]

_HUB_ID = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]*/[A-Za-z0-9][A-Za-z0-9_.\-]*")
_DATA_SUFFIXES = (".hdf5", ".h5", ".mcap", ".parquet", ".json", ".tfrecord", ".pkl", ".pickle")
ALLOW_PATTERNS = ("meta/*", "data/*")
INSTALL_HINT = "pip install 'calibra[hub]'"


def is_hub_id(text: str) -> bool:
    """True when ``text`` reads as a Hub repository id ``org/name`` (not a file path).

    Exactly one ``/``, no leading ``.``/``/``/``~``, and no data-file suffix: ``lerobot/pusht``
    is an id, ``./data/x``, ``/abs/path`` and ``runs/demo.hdf5`` are not.
    """
    return bool(_HUB_ID.fullmatch(text)) and not text.lower().endswith(_DATA_SUFFIXES)


def _env_dir(name: str, default: Path) -> Path:
    value = os.environ.get(name)
    return Path(value).expanduser() if value else default


def _hf_home() -> Path:
    return _env_dir("HF_HOME", Path.home() / ".cache" / "huggingface")


def _is_dataset_root(path: Path) -> bool:
    return (path / "meta" / "info.json").is_file()


def _snapshot(repo_cache: Path) -> Path | None:
    """The snapshot ``refs/main`` names, else the newest one holding ``meta/info.json``."""
    snapshots = repo_cache / "snapshots"
    main_ref = repo_cache / "refs" / "main"
    if main_ref.is_file():
        named = snapshots / main_ref.read_text(encoding="utf-8").strip()
        if _is_dataset_root(named):
            return named
    if not snapshots.is_dir():
        return None
    found = [p for p in snapshots.iterdir() if _is_dataset_root(p)]
    return max(found, key=lambda p: (p.stat().st_mtime, p.name)) if found else None


@dataclass(frozen=True)
class HubLookup:
    """Where a Hub id was looked for, and what was found.

    Attributes
    ----------
    repo_id : str
    searched : tuple of Path
        Every directory checked for ``meta/info.json``, in order.
    found : Path or None
        The first that holds it.
    """

    repo_id: str
    searched: tuple[Path, ...]
    found: Path | None

    def describe(self) -> str:
        """'looked in A, B, C' for error messages."""
        return "looked in " + ", ".join(str(p) for p in self.searched)


def find_local(repo_id: str, *, root: str | os.PathLike[str] | None = None) -> HubLookup:
    """Search ``root``, the LeRobot cache and the Hub cache for ``repo_id`` (no network)."""
    org, name = repo_id.split("/")
    candidates: list[Path] = []
    if root is not None:
        candidates += [Path(root).expanduser(), Path(root).expanduser() / org / name]
    candidates.append(_env_dir("HF_LEROBOT_HOME", _hf_home() / "lerobot") / org / name)
    repo_cache = _env_dir("HF_HUB_CACHE", _hf_home() / "hub") / f"datasets--{org}--{name}"
    snapshot = _snapshot(repo_cache)
    candidates.append(snapshot if snapshot is not None else repo_cache / "snapshots")
    found = next((c for c in candidates if _is_dataset_root(c)), None)
    return HubLookup(repo_id, tuple(candidates), found)


def _download_errors(hub: object) -> tuple[type[BaseException], ...]:
    """Exception types a failed download raises (network, missing repo, offline mode)."""
    errors: list[type[BaseException]] = [OSError, ValueError]
    hub_errors = getattr(hub, "errors", None)
    for name in ("HfHubHTTPError", "LocalEntryNotFoundError", "IncompleteSnapshotError"):
        error = getattr(hub_errors, name, None)
        if isinstance(error, type) and issubclass(error, BaseException):
            errors.append(error)
    import contextlib
    import importlib

    for client in ("httpx", "httpx2"):  # huggingface_hub >= 1.0 talks HTTP through one of them
        with contextlib.suppress(ImportError, AttributeError):
            errors.append(importlib.import_module(client).HTTPError)
    return tuple(errors)


def _cache_dir(repo_id: str) -> Path:
    org, name = repo_id.split("/")
    return _env_dir("HF_HUB_CACHE", _hf_home() / "hub") / f"datasets--{org}--{name}"


def cached_snapshot_problem(repo_id: str) -> str | None:
    """Why the Hub-cache snapshot of ``repo_id`` must not be used, or None (no network).

    ``huggingface_hub`` keeps the repository's file listing next to the snapshot; when a
    download was interrupted, files of ``meta/`` or ``data/`` in that listing are missing
    from the snapshot. Without ``huggingface_hub`` or without a cached listing nothing can
    be checked, and None is returned.
    """
    try:
        import huggingface_hub as hub
        from huggingface_hub.errors import IncompleteSnapshotError
    except ImportError:
        return None
    try:
        hub.snapshot_download(
            repo_id,
            repo_type="dataset",
            allow_patterns=list(ALLOW_PATTERNS),
            local_files_only=True,
        )
    except IncompleteSnapshotError as err:
        return str(err)
    except _download_errors(hub):  # no refs or listing to check against: nothing to say
        return None
    return None


def download_hub_dataset(repo_id: str, *, lookup: HubLookup | None = None) -> Path:
    """Download ``meta/`` and ``data/`` of dataset ``repo_id`` into the Hub cache.

    Raises
    ------
    MissingDependencyError
        ``huggingface_hub`` is not installed (names ``pip install 'calibra[hub]'``).
    DatasetError
        The download failed (offline, unknown repository) or gave no ``meta/info.json``.
    """
    lookup = find_local(repo_id) if lookup is None else lookup
    try:
        import huggingface_hub as hub
    except ImportError as err:
        raise MissingDependencyError(
            f"{repo_id!r} is not a local path and no local copy was found ({lookup.describe()}); "
            f"downloading it from the Hugging Face Hub needs huggingface_hub: {INSTALL_HINT}"
        ) from err
    try:
        local = hub.snapshot_download(
            repo_id, repo_type="dataset", allow_patterns=list(ALLOW_PATTERNS)
        )
    except _download_errors(hub) as err:
        endpoint = os.environ.get("HF_ENDPOINT") or "https://huggingface.co"
        raise DatasetError(
            f"cannot download dataset {repo_id!r} (meta/ and data/) from {endpoint}: "
            f"{type(err).__name__}: {err}. What was downloaded stays in {_cache_dir(repo_id)}: "
            f"run the command again (online) to resume. No complete local copy either "
            f"({lookup.describe()}); or pass a local path or --root DIR",
            path=repo_id,
        ) from err
    if not _is_dataset_root(Path(local)):
        raise DatasetError(
            f"downloaded {repo_id!r} to {local}, but it holds no meta/info.json: expected a "
            "LeRobot dataset repository",
            path=local,
        )
    return Path(local)


def resolve_dataset_path(
    path: str | os.PathLike[str],
    *,
    root: str | os.PathLike[str] | None = None,
    download: bool = True,
) -> Path:
    """A local dataset path for ``path``, which may be a Hub id like ``lerobot/pusht``.

    Parameters
    ----------
    path : path-like
        A local path (returned unchanged when it exists or is not an ``org/name`` id).
    root : path-like or None, default=None
        A local directory searched first (the dataset itself or a parent of ``org/name``).
    download : bool, default=True
        Allow a download when no local copy exists; ``HF_HUB_OFFLINE=1`` also forbids it.

    Returns
    -------
    Path

    Raises
    ------
    DatasetError
        An id with no local copy while offline (the message lists where it looked), or a
        failed download.
    MissingDependencyError
        A download is needed and ``huggingface_hub`` is absent.
    """
    text = os.fspath(path)
    if os.path.lexists(text) or not is_hub_id(text):
        return Path(text)
    lookup = find_local(text, root=root)
    incomplete = None
    if lookup.found is not None and lookup.found.is_relative_to(_cache_dir(text)):
        incomplete = cached_snapshot_problem(text)
    if lookup.found is not None and incomplete is None:
        return lookup.found
    offline = os.environ.get("HF_HUB_OFFLINE", "").strip().lower() in ("1", "true", "yes", "on")
    if offline or not download:
        why = "HF_HUB_OFFLINE is set" if offline else "downloads are off"
        found = (
            f"the cached copy is incomplete ({incomplete})"
            if incomplete
            else f"no local copy holds meta/info.json ({lookup.describe()})"
        )
        raise DatasetError(
            f"{text!r} is not a local path and looks like a Hugging Face Hub dataset id, but "
            f"{found} and {why}. Pass a local path, --root DIR, or go online",
            path=text,
        )
    return download_hub_dataset(text, lookup=lookup)

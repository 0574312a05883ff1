"""TFDS on-disk metadata of an RLDS dataset: version dir, shard order, features.json, dataset_info.

Layout (``tensorflow_datasets`` ``DatasetBuilder.download_and_prepare`` output)::

    NAME/VERSION/dataset_info.json     name, version, splits[].shardLengths, ...
    NAME/VERSION/features.json         FeaturesDict tree (steps -> sequence -> feature -> ...)
    NAME/VERSION/NAME-SPLIT.tfrecord-00000-of-00004  (filepathTemplate
                                        "{DATASET}-{SPLIT}.{FILEFORMAT}-{SHARD_X_OF_Y}")

See ``docs/formats-rlds.md`` for the sources.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass
from pathlib import Path

from calibra_engine.errors import DatasetError, SchemaError
from calibra_engine.formats.paths import relative_name

__all__ = [
    "FeatureSpec",
    "declared_control_frequency_hz",
    "declared_shard_lengths",
    "find_data_dir",
    "flatten_features",
    "is_shard_name",
    "read_json",
    "sort_shards",
]

_SHARD = re.compile(r"^(?P<name>.+)-(?P<split>[^-]+)\.tfrecord-(?P<index>\d+)-of-(?P<count>\d+)$")
_METADATA_FILES = ("dataset_info.json", "features.json")
_FREQUENCY_KEYS = ("controlfrequencyhz", "controlfrequency", "controlhz", "frequencyhz", "fps")


@dataclass(frozen=True)
class FeatureSpec:
    """One leaf of features.json, under its flattened serialized key.

    Attributes
    ----------
    key : str
        Serialized key, path components joined by ``/`` (``steps/observation/state``).
    kind : str
        features.json entry: ``tensor``, ``image``, ``text``, ``classLabel`` or ``other``.
    dtype : str or None
        Declared dtype (``float32``, ``bool``, ``uint8`` ...).
    shape : tuple of int or None
        Declared shape of one value (per step for step features); ``-1`` for an unknown
        dimension; None when features.json gives none.
    encoding : str or None
        Tensor ``encoding`` (``none``, ``bytes``, ``zlib``).
    """

    key: str
    kind: str
    dtype: str | None
    shape: tuple[int, ...] | None
    encoding: str | None = None

    @property
    def values_per_step(self) -> int | None:
        """Product of the declared shape; None when unknown or variable."""
        if self.shape is None or any(dim < 0 for dim in self.shape):
            return None
        count = 1
        for dim in self.shape:
            count *= dim
        return count


def is_shard_name(name: str) -> bool:
    """Whether a file name looks like a TFRecord shard (``*.tfrecord*``)."""
    return ".tfrecord" in name and not name.endswith((".json", ".tmp"))


def _has_shards(directory: Path) -> bool:
    try:
        return any(p.is_file() and is_shard_name(p.name) for p in directory.iterdir())
    except OSError:
        return False


def _version_key(path: Path) -> tuple[tuple[int, ...], str]:
    numbers = tuple(int(part) for part in re.findall(r"\d+", path.name))
    return numbers, path.name


def find_data_dir(root: Path) -> tuple[Path | None, list[str]]:
    """The directory holding shards plus metadata: ``root`` or one version dir below it.

    Returns
    -------
    data_dir : Path or None
        None when neither ``root`` nor a direct subdirectory has ``*.tfrecord*`` shards
        next to ``dataset_info.json`` or ``features.json``.
    warnings : list of str
        E.g. several version directories (the highest version is used).
    """
    if not root.is_dir():
        return None, []

    def qualifies(directory: Path) -> bool:
        has_meta = any((directory / name).is_file() for name in _METADATA_FILES)
        return has_meta and _has_shards(directory)

    if qualifies(root):
        return root, []
    try:
        candidates = sorted(
            (d for d in root.iterdir() if d.is_dir() and qualifies(d)), key=_version_key
        )
    except OSError:
        return None, []
    if not candidates:
        return None, []
    warnings = []
    if len(candidates) > 1:
        names = ", ".join(d.name for d in candidates)
        warnings.append(
            f"{len(candidates)} dataset versions found ({names}); loading the highest, "
            f"{candidates[-1].name}"
        )
    return candidates[-1], warnings


def read_json(path: Path, *, root: Path) -> dict | None:
    """A JSON object file, or None if absent.

    Raises
    ------
    DatasetError
        The file exists but is not a JSON object.
    """
    if not path.is_file():
        return None
    try:
        value = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise DatasetError(
            f"expected {relative_name(path, root)} to be JSON; cannot parse it: {err}", path=path
        ) from err
    if not isinstance(value, dict):
        raise DatasetError(
            f"expected a JSON object in {relative_name(path, root)}; found {type(value).__name__}",
            path=path,
        )
    return value


def sort_shards(paths: list[Path], info: dict | None) -> list[Path]:
    """Shards in reading order: split order of dataset_info.json (else by name), then index."""
    split_order = [s.get("name") for s in (info or {}).get("splits", []) if isinstance(s, dict)]

    def key(path: Path) -> tuple:
        match = _SHARD.match(path.name)
        if match is None:
            return (1, len(split_order), "", 0, path.name)
        split = match["split"]
        rank = split_order.index(split) if split in split_order else len(split_order)
        return (0, rank, split, int(match["index"]), path.name)

    return sorted(paths, key=key)


def declared_shard_lengths(info: dict | None) -> dict[str, list[int]]:
    """``splits[].shardLengths`` per split name (episodes per shard), as ints."""
    lengths: dict[str, list[int]] = {}
    for split in (info or {}).get("splits", []):
        if isinstance(split, dict) and isinstance(split.get("shardLengths"), list):
            try:
                lengths[str(split.get("name"))] = [int(n) for n in split["shardLengths"]]
            except (TypeError, ValueError):
                continue
    return lengths


def declared_control_frequency_hz(info: dict | None) -> float | None:
    """A control frequency declared in dataset_info.json (top level or one level down).

    TFDS defines no such field; datasets that record one use keys like
    ``control_frequency_hz`` / ``control_frequency`` / ``fps`` (matched case- and
    underscore-insensitively).
    """
    if not info:
        return None
    scopes = [info, *(v for v in info.values() if isinstance(v, dict))]
    for scope in scopes:
        normalized = {str(k).lower().replace("_", ""): v for k, v in scope.items()}
        for name in _FREQUENCY_KEYS:
            try:
                value = float(normalized[name])
            except (KeyError, TypeError, ValueError):
                continue
            if value > 0:
                return value
    return None


def _shape(tensor: dict) -> tuple[int, ...] | None:
    shape = tensor.get("shape")
    if not isinstance(shape, dict):
        return None
    dims = shape.get("dimensions", [])
    try:
        return tuple(int(d) for d in dims)
    except (TypeError, ValueError):
        return None


def _walk(node: dict, prefix: str, out: dict[str, FeatureSpec]) -> None:
    if "featuresDict" in node:
        for name, child in node["featuresDict"].get("features", {}).items():
            if isinstance(child, dict):
                _walk(child, f"{prefix}/{name}" if prefix else name, out)
    elif "sequence" in node:  # tfds Dataset / Sequence: same key, one value per step
        feature = node["sequence"].get("feature", {})
        if isinstance(feature, dict):
            _walk(feature, prefix, out)
    elif "tensor" in node or "image" in node:
        kind = "tensor" if "tensor" in node else "image"
        body = node[kind] if isinstance(node[kind], dict) else {}
        encoding = body.get("encoding") or body.get("encodingFormat")
        out[prefix] = FeatureSpec(prefix, kind, body.get("dtype"), _shape(body), encoding)
    elif "text" in node:
        out[prefix] = FeatureSpec(prefix, "text", "string", ())
    elif "classLabel" in node:
        out[prefix] = FeatureSpec(prefix, "classLabel", "int64", ())
    else:
        out[prefix] = FeatureSpec(prefix, "other", None, None)


def flatten_features(features: dict | None, *, name: str) -> dict[str, FeatureSpec]:
    """Leaves of a features.json tree by serialized key, in file order.

    Raises
    ------
    SchemaError
        The file has no ``featuresDict`` at its top.
    """
    if features is None:
        return {}
    if "featuresDict" not in features:
        raise SchemaError(
            f"expected a top-level 'featuresDict' in {name}; found keys {sorted(features)}",
            path=name,
        )
    out: dict[str, FeatureSpec] = {}
    _walk(features, "", out)
    return out

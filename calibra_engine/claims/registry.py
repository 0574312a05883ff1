"""Claim registry: load and validate the claims, checks and reference profiles in claims/."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from calibra_engine.claims import validated
from calibra_engine.errors import ClaimError
from calibra_engine.package_data import data_dir

__all__ = [
    "PROFILE_SCHEMA_VERSION",
    "Check",
    "Claim",
    "ClaimSet",
    "Profile",
    "claims_dir",
    "load_claims",
    "load_profiles",
    "parse_profile",
    "profiles_dir",
]

PROFILE_SCHEMA_VERSION = "1.0"


def claims_dir() -> Path:
    """Directory holding ``claims/*.json``: ``$CALIBRA_CLAIMS_DIR``, else the shipped claims.

    The shipped claims are the package data of an installed wheel, or the repository's
    ``claims/`` in a checkout (see :func:`calibra_engine.package_data.data_dir`).
    """
    override = os.environ.get("CALIBRA_CLAIMS_DIR")
    if override:
        return Path(override)
    return data_dir("claims")


@dataclass(frozen=True)
class Claim:
    """A falsifiable threshold on one per-episode metric.

    ``direction == "max"`` flags an episode whose value is above ``threshold``; ``"min"``
    flags one below it. ``fail_threshold`` (optional) escalates the flag to FAIL.
    """

    id: str
    status: str
    axis: str
    metric: str
    assertion: str
    threshold: float
    direction: str
    severity: str
    advice: str
    source: str
    applies_to: Mapping[str, Any]
    falsification: Mapping[str, Any]
    fail_threshold: float | None = None
    policy_penalties: Mapping[str, Any] = field(default_factory=dict)
    parameters: Mapping[str, float] = field(default_factory=dict)
    path: str = ""

    def exceeds(self, value: float, threshold: float | None = None) -> bool:
        """True when ``value`` is past ``threshold`` (default: this claim's) in its direction."""
        limit = self.threshold if threshold is None else threshold
        return value > limit if self.direction == "max" else value < limit


@dataclass(frozen=True)
class Check:
    """A definitional fault check (NaN, clock going backwards): no threshold, always a fault."""

    id: str
    axis: str
    metric: str
    severity: str
    advice: str


@dataclass(frozen=True)
class ClaimSet:
    """All active claims and checks, addressable by id and by metric."""

    claims: tuple[Claim, ...]
    checks: tuple[Check, ...]

    def __iter__(self) -> Iterator[Claim]:
        return iter(self.claims)

    def __len__(self) -> int:
        return len(self.claims)

    def by_id(self, claim_id: str) -> Claim | Check:
        """The claim or check called ``claim_id``.

        Raises
        ------
        ClaimError
            No claim or check has that id.
        """
        for item in (*self.claims, *self.checks):
            if item.id == claim_id:
                return item
        known = ", ".join(sorted(c.id for c in (*self.claims, *self.checks)))
        raise ClaimError(f"unknown claim id '{claim_id}'; known: {known}")

    def for_metric(self, metric: str) -> Claim | None:
        """The active claim that thresholds ``metric``, or None."""
        return next((c for c in self.claims if c.metric == metric), None)

    def parameter(self, metric: str, name: str) -> float:
        """Detector parameter ``name`` of the active claim on ``metric``.

        Every detector parameter lives in a claim (``schema.json`` requires them per
        metric), so there is no code default that could disagree with the claim.

        Raises
        ------
        ClaimError
            No active claim thresholds ``metric``, or it has no parameter ``name``.
        """
        claim = self.for_metric(metric)
        if claim is None or name not in claim.parameters:
            where = f"claim {claim.id}" if claim else f"no active claim on '{metric}'"
            raise ClaimError(
                f"expected detector parameter '{name}' for metric '{metric}' ({where})"
            )
        return float(claim.parameters[name])


def _schema(directory: Path) -> tuple[dict[str, Any], bytes]:
    """The claim schema of ``directory``, parsed, and its bytes (part of every stamp)."""
    path = directory / "schema.json"
    try:
        raw = path.read_bytes()
        return json.loads(raw), raw
    except (OSError, json.JSONDecodeError) as err:
        raise ClaimError(f"cannot read the claim schema {path}: {err}", path=path) from err


def _read_json(path: Path) -> Any:
    return _read_json_bytes(path)[0]


def _read_json_bytes(path: Path) -> tuple[Any, bytes]:
    try:
        raw = path.read_bytes()
        return json.loads(raw), raw
    except json.JSONDecodeError as err:
        raise ClaimError(
            f"{path.name}: invalid JSON at line {err.lineno} column {err.colno}: {err.msg}",
            path=path,
        ) from err
    except OSError as err:
        raise ClaimError(f"cannot read claim file {path}: {err.strerror}", path=path) from err


def _validate(
    document: Any, schema: tuple[Mapping[str, Any], bytes], path: Path, raw: bytes
) -> None:
    """Schema-check ``document`` (skipped when these bytes passed before), then its id."""
    schema_document, schema_bytes = schema
    if not validated.is_stamped(schema_bytes, raw):
        import jsonschema

        validator = jsonschema.Draft202012Validator(schema_document)
        errors = sorted(validator.iter_errors(document), key=lambda e: list(e.absolute_path))
        if errors:
            first = errors[0]
            field_path = "/".join(str(p) for p in first.absolute_path) or "(top level)"
            raise ClaimError(f"{path.name}: field '{field_path}': {first.message}", path=path)
        validated.stamp(schema_bytes, raw)
    if document["id"] != path.stem:
        raise ClaimError(
            f"{path.name}: field 'id' is '{document['id']}' but the file name says '{path.stem}'",
            path=path,
        )


def _load_checks(directory: Path) -> tuple[Check, ...]:
    path = directory / "checks.json"
    document = _read_json(path)
    try:
        return tuple(
            Check(c["id"], c["axis"], c["metric"], c["severity"], c["advice"])
            for c in document["checks"]
        )
    except (KeyError, TypeError) as err:
        raise ClaimError(
            f"{path.name}: each check needs id, axis, metric, severity, advice: {err}"
        ) from err


def load_claims(directory: str | Path | None = None, *, include_retired: bool = False) -> ClaimSet:
    """Load and validate every ``<id>.json`` claim plus ``checks.json`` in ``directory``.

    Parameters
    ----------
    directory : path, optional
        Defaults to :func:`claims_dir`.
    include_retired : bool, default=False
        Also return claims whose status is ``retired``.

    Raises
    ------
    ClaimError
        A file is not valid JSON, breaks ``schema.json`` (the message names file and field),
        or two claims threshold the same metric.
    """
    return _load_claims_cached(Path(directory or claims_dir()).resolve(), include_retired)


@lru_cache(maxsize=8)
def _load_claims_cached(directory: Path, include_retired: bool) -> ClaimSet:
    if not directory.is_dir():
        raise ClaimError(f"claims directory {directory} does not exist", path=directory)
    schema = _schema(directory)
    claims = []
    for path in sorted(directory.glob("*.*.json")):
        document, raw = _read_json_bytes(path)
        _validate(document, schema, path, raw)
        if document["status"] == "retired" and not include_retired:
            continue
        claims.append(Claim(**document, path=str(path)))
    seen: dict[str, str] = {}
    for claim in claims:
        if claim.metric in seen:
            raise ClaimError(
                f"claims {seen[claim.metric]} and {claim.id} both threshold metric '{claim.metric}'"
            )
        seen[claim.metric] = claim.id
    return ClaimSet(tuple(claims), _load_checks(directory))


def profiles_dir(directory: str | Path | None = None) -> Path:
    """Directory of the reference profiles: ``<claims dir>/profiles``."""
    return Path(directory or claims_dir()) / "profiles"


@dataclass(frozen=True)
class Profile:
    """A profiled reference dataset (``claims/profiles/<name>.json``, written by ``calibra profile``).

    Attributes
    ----------
    name : str
    dataset_class : str
        ``real``, ``sim`` or ``scripted``.
    control : str
        ``position`` or ``velocity``.
    data_fingerprint : str
        ``sha256:<hex>`` of the loaded arrays; equal data gives equal fingerprints.
    dataset : mapping
        Dataset facts: ``n_episodes``, ``n_steps``, ``fps_hz``, ``timestamps_synthesized`` ...
    metrics : mapping
        Dataset-level metrics ``{name: {"value", "ci95", "unit", "axis"}}``.
    claim_statistics : mapping
        ``{claim_id: {"threshold", "flagged_episode_rate", "dataset_mean", "ci95_low",
        "ci95_high", ...}}``: what each claim's falsification rule reads.
    """

    name: str
    dataset_class: str
    control: str
    data_fingerprint: str
    dataset: Mapping[str, Any]
    metrics: Mapping[str, Any]
    claim_statistics: Mapping[str, Mapping[str, Any]]
    calibra_version: str
    source: Mapping[str, Any]
    path: str = ""

    def facts(self) -> dict[str, Any]:
        """Facts a falsification rule's ``applies_if`` may test."""
        return {
            "dataset_class": self.dataset_class,
            "control": self.control,
            "timestamps_synthesized": self.dataset.get("timestamps_synthesized"),
            "n_episodes": self.dataset.get("n_episodes", 0),
            "n_steps": self.dataset.get("n_steps", 0),
        }


_PROFILE_FIELDS = {
    "schema_version": str,
    "name": str,
    "dataset_class": str,
    "control": str,
    "data_fingerprint": str,
    "calibra_version": str,
    "source": dict,
    "dataset": dict,
    "metrics": dict,
    "claim_statistics": dict,
}


def parse_profile(document: Any, path: Path) -> Profile:
    """A :class:`Profile` from a parsed profile document read from ``path``.

    Raises
    ------
    ClaimError
        A field is missing or has the wrong type (the message names file and field).
    """
    if not isinstance(document, dict):
        raise ClaimError(f"{path.name}: expected a JSON object, found {type(document).__name__}")
    for key, kind in _PROFILE_FIELDS.items():
        if not isinstance(document.get(key), kind):
            found = type(document[key]).__name__ if key in document else "nothing"
            raise ClaimError(
                f"{path.name}: field '{key}': expected {kind.__name__}, found {found}", path=path
            )
    if document["schema_version"] != PROFILE_SCHEMA_VERSION:
        raise ClaimError(
            f"{path.name}: field 'schema_version': expected '{PROFILE_SCHEMA_VERSION}', "
            f"found '{document['schema_version']}'",
            path=path,
        )
    if document["dataset_class"] not in ("real", "sim", "scripted"):
        raise ClaimError(
            f"{path.name}: field 'dataset_class': expected real, sim or scripted, "
            f"found '{document['dataset_class']}'",
            path=path,
        )
    fields = {k: document[k] for k in _PROFILE_FIELDS if k != "schema_version"}
    return Profile(**fields, path=str(path))


def load_profiles(directory: str | Path | None = None) -> tuple[Profile, ...]:
    """Load every ``*.json`` reference profile in ``directory`` (default :func:`profiles_dir`).

    Returns
    -------
    tuple of Profile
        Sorted by name; empty when the directory does not exist.

    Raises
    ------
    ClaimError
        A profile is not valid JSON or lacks a field (the message names file and field).
    """
    directory = Path(directory) if directory is not None else profiles_dir()
    if not directory.is_dir():
        return ()
    profiles = [parse_profile(_read_json(p), p) for p in sorted(directory.glob("*.json"))]
    return tuple(sorted(profiles, key=lambda p: p.name))

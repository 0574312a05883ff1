"""Claim registry: load and validate the threshold claims and definitional checks in claims/."""

from __future__ import annotations

import json
import os
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Any

from calibra_engine.errors import ClaimError

__all__ = [
    "Check",
    "Claim",
    "ClaimSet",
    "claims_dir",
    "load_claims",
]

_PACKAGE_ROOT = Path(__file__).resolve().parents[1]


def claims_dir() -> Path:
    """Directory holding ``claims/*.json``: ``$CALIBRA_CLAIMS_DIR`` or the repository's ``claims/``."""
    return Path(os.environ.get("CALIBRA_CLAIMS_DIR", _PACKAGE_ROOT / "claims"))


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


def _schema(directory: Path) -> dict[str, Any]:
    path = directory / "schema.json"
    try:
        return json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ClaimError(f"cannot read the claim schema {path}: {err}", path=path) from err


def _read_json(path: Path) -> Any:
    try:
        return json.loads(path.read_text())
    except json.JSONDecodeError as err:
        raise ClaimError(
            f"{path.name}: invalid JSON at line {err.lineno} column {err.colno}: {err.msg}",
            path=path,
        ) from err
    except OSError as err:
        raise ClaimError(f"cannot read claim file {path}: {err.strerror}", path=path) from err


def _validate(document: Any, schema: Mapping[str, Any], path: Path) -> None:
    import jsonschema

    validator = jsonschema.Draft202012Validator(schema)
    errors = sorted(validator.iter_errors(document), key=lambda e: list(e.absolute_path))
    if errors:
        first = errors[0]
        field_path = "/".join(str(p) for p in first.absolute_path) or "(top level)"
        raise ClaimError(f"{path.name}: field '{field_path}': {first.message}", path=path)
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
        document = _read_json(path)
        _validate(document, schema, path)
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

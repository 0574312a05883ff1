"""Content-addressed stamps of claim files that already passed schema validation.

Validating the shipped claims needs ``jsonschema``, whose import alone costs ~0.15 s — more
than an audit of 100,000 steps. A claim file whose exact bytes (together with the exact
bytes of ``schema.json``) passed validation once cannot fail it later, so after a success
an empty stamp named by the SHA-256 of both is written under the user's cache directory;
the next load that finds the stamp skips the schema check. Any edit of the file or the
schema changes the digest and validates again, so a broken claim is always reported.
The cheap checks (file name vs ``id``, one claim per metric) run on every load.

The cache lives in ``$CALIBRA_CACHE_DIR``, else ``$XDG_CACHE_HOME/calibra``, else
``~/.cache/calibra``; set ``CALIBRA_CACHE_DIR`` to an empty string to turn stamps off.
A cache that cannot be written is ignored (the load validates every time).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

__all__ = ["is_stamped", "stamp", "stamp_name"]

# bump when the validation itself changes (another draft, extra checks), to void old stamps
VALIDATION_VERSION = b"calibra-claims-v1"


def _stamp_dir() -> Path | None:
    override = os.environ.get("CALIBRA_CACHE_DIR")
    if override is not None:
        return Path(override) / "claims-validated" if override else None
    xdg = os.environ.get("XDG_CACHE_HOME")
    base = Path(xdg) if xdg else Path.home() / ".cache"
    return base / "calibra" / "claims-validated"


def stamp_name(schema: bytes, document: bytes) -> str:
    """Hex SHA-256 of the validation version, the schema's bytes and the document's bytes."""
    digest = hashlib.sha256(VALIDATION_VERSION)
    for part in (schema, document):
        digest.update(len(part).to_bytes(8, "little"))
        digest.update(part)
    return digest.hexdigest()


def is_stamped(schema: bytes, document: bytes) -> bool:
    """Whether these exact bytes passed validation before (False when stamps are off)."""
    directory = _stamp_dir()
    return directory is not None and (directory / stamp_name(schema, document)).is_file()


def stamp(schema: bytes, document: bytes) -> None:
    """Record that these bytes passed validation; silently nothing if the cache is unwritable."""
    directory = _stamp_dir()
    if directory is None:
        return
    try:
        directory.mkdir(parents=True, exist_ok=True)
        # an empty file appears whole or not at all: no partial stamp can exist
        (directory / stamp_name(schema, document)).touch()
    except OSError:
        pass

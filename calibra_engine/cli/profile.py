"""``calibra profile``: measure a reference dataset and write claims/profiles/NAME.json."""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from pathlib import Path

from calibra_engine.cli._common import (
    add_command,
    add_dataset_arguments,
    load_with_progress,
    write_text_atomic,
)

__all__ = ["register"]

HELP = "profile a reference dataset: the evidence claims are checked against"
EPILOG = """\
examples:
  calibra profile ../shared/datasets/so101_record_test --name so101_record_test
  calibra profile demo.hdf5 --name robosuite_lift --class sim --control velocity

Writes <claims dir>/profiles/NAME.json (metrics with CIs, dataset facts, calibra version,
data fingerprint, and the statistic each claim's falsification rule reads).
"""

_NAME = re.compile(r"^[a-z0-9][a-z0-9_.-]*$")


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``profile`` sub-command."""
    parser = add_command(commands, "profile", help=HELP, epilog=EPILOG)
    add_dataset_arguments(parser, control=False)  # --control here is the profile's class
    parser.add_argument("--name", required=True, help="profile name (lowercase, digits, _ . -)")
    parser.add_argument(
        "--class", dest="dataset_class", choices=("real", "sim", "scripted"), default="real"
    )
    parser.add_argument("--control", choices=("position", "velocity"), default="position")
    parser.add_argument("--out-dir", help="directory to write to (default <claims dir>/profiles)")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    parser.set_defaults(handler=run)


def _relative_source(path: str) -> str:
    """The dataset path relative to the shared datasets directory when it lies inside it."""
    root = os.environ.get("CALIBRA_DATA_DIR")
    candidates = [Path(root)] if root else []
    candidates.append(Path(__file__).resolve().parents[2].parent / "shared" / "datasets")
    resolved = Path(path).resolve()
    for base in candidates:
        try:
            return resolved.relative_to(base.resolve()).as_posix()
        except ValueError:
            continue
    return path


def _check_out_dir(out_dir: str | None) -> None:
    """Refuse to write profiles into an installed package (a wheel's copy of claims/)."""
    import os

    from calibra_engine.claims import profiles_dir
    from calibra_engine.errors import OptionError
    from calibra_engine.package_data import is_packaged

    if out_dir or os.environ.get("CALIBRA_CLAIMS_DIR") or not is_packaged("claims"):
        return
    raise OptionError(
        f"the claims of this calibra install are package data ({profiles_dir()}); "
        "pass --out-dir DIR, or set CALIBRA_CLAIMS_DIR to the claims/ of a checkout"
    )


def run(args: argparse.Namespace) -> int:
    """Audit, build the profile, write it, show what it says about each claim."""
    from calibra_engine.audit import audit_batch
    from calibra_engine.claims import load_claims, parse_profile, profiles_dir
    from calibra_engine.claims.evidence import evaluate_claim
    from calibra_engine.claims.profiles import build_profile
    from calibra_engine.errors import OptionError

    if not _NAME.match(args.name):
        raise OptionError(f"--name must match {_NAME.pattern}; got '{args.name}'")
    _check_out_dir(args.out_dir)
    claims = load_claims()
    batch = load_with_progress(args)
    report = audit_batch(batch, claims=claims, rng=args.seed)
    document = build_profile(
        batch,
        report,
        claims,
        name=args.name,
        dataset_class=args.dataset_class,
        control=args.control,
        source_path=_relative_source(args.path),
    )
    out_dir = Path(args.out_dir) if args.out_dir else profiles_dir()
    path = write_text_atomic(out_dir / f"{args.name}.json", json.dumps(document, indent=2) + "\n")
    sys.stdout.write(f"wrote {path}\n")
    profile = parse_profile(document, path)
    for claim in claims:
        evidence = evaluate_claim(claim, profile)
        mark = "CONTRADICTS" if evidence.outcome == "contradicts" else evidence.outcome
        sys.stdout.write(f"  {claim.id:42s} {mark:14s} {evidence.reason}\n")
    return 0

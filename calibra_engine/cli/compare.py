"""``calibra compare``: per-metric differences between two datasets with bootstrap CIs."""

from __future__ import annotations

import argparse
import json
import sys
from types import SimpleNamespace

from calibra_engine.cli._common import add_command, add_control_argument

__all__ = ["register"]

HELP = "compare two datasets: per-metric difference B - A with a 95 percent bootstrap CI"
EPILOG = """\
examples:
  calibra compare old_dataset new_dataset
  calibra compare a.hdf5 b.hdf5 --json

Episodes of A and B are resampled independently; '*' marks a CI that excludes zero.
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``compare`` sub-command."""
    parser = add_command(commands, "compare", help=HELP, epilog=EPILOG)
    parser.add_argument("path_a", metavar="A", help="first dataset")
    parser.add_argument("path_b", metavar="B", help="second dataset")
    parser.add_argument("--format", default="auto", help="format of both (default auto)")
    add_control_argument(parser)  # of both
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    parser.add_argument("--n-resamples", type=int, default=1000, help="default 1000")
    parser.add_argument("--json", action="store_true", help="print JSON")
    parser.set_defaults(handler=run)


def _fmt(value: float) -> str:
    return "n/a" if value != value else f"{value:.4g}"  # NaN != NaN


def run(args: argparse.Namespace) -> int:
    """Load and audit both, compare, print."""
    from calibra_engine.audit import audit_batch
    from calibra_engine.cli._common import load_with_progress
    from calibra_engine.errors import OptionError
    from calibra_engine.reports.compare import compare_reports

    if args.n_resamples < 10:
        raise OptionError(f"--n-resamples must be at least 10; got {args.n_resamples}")
    reports = []
    for path in (args.path_a, args.path_b):
        spec = SimpleNamespace(
            path=path,
            format=args.format,
            action_key=None,
            state_key=None,
            dataset_control=args.dataset_control,
        )
        reports.append(audit_batch(load_with_progress(spec, quiet=args.json), rng=args.seed))
    rows = compare_reports(*reports, n_resamples=args.n_resamples, rng=args.seed)
    if args.json:
        document = {"a": args.path_a, "b": args.path_b, "metrics": [r.to_dict() for r in rows]}
        sys.stdout.write(json.dumps(document, indent=2) + "\n")
        return 0
    sys.stdout.write(f"A = {args.path_a}\nB = {args.path_b}\n")
    sys.stdout.write(f"{'metric':30s} {'A':>10s} {'B':>10s} {'B - A':>10s}  95% CI of B - A\n")
    for r in rows:
        mark = "*" if r.significant else " "
        sys.stdout.write(
            f"{r.metric:30s} {_fmt(r.mean_a):>10s} {_fmt(r.mean_b):>10s} "
            f"{_fmt(r.difference):>10s}{mark} [{_fmt(r.ci95[0])}, {_fmt(r.ci95[1])}]\n"
        )
    n_significant = sum(r.significant for r in rows)
    sys.stdout.write(f"{n_significant} significant change(s) (* : 95% CI excludes 0)\n")
    return 0

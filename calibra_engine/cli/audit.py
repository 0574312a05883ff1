"""``calibra audit``: four-axis audit of a dataset with bootstrap CIs and per-episode verdicts."""

from __future__ import annotations

import argparse
import sys

from calibra_engine.cli._common import add_dataset_arguments, load_with_progress, write_text_atomic

__all__ = ["register"]

HELP = "audit a dataset: timing, smoothness, coverage, task structure and faults"
EPILOG = """\
examples:
  calibra audit assets/demo
  calibra audit ../shared/datasets/g1_inspire_lerobot --out report.json --markdown report.md
  calibra audit data.hdf5 --json | jq '.summary'
  calibra audit mydata --episodes-csv episodes.csv

exit codes: 0 audit ran (whatever it found), 2 the dataset or an option is unusable.
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``audit`` sub-command."""
    parser = commands.add_parser(
        "audit",
        help=HELP,
        description=HELP,
        epilog=EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_dataset_arguments(parser)
    parser.add_argument("--json", action="store_true", help="print the full JSON report to stdout")
    parser.add_argument("--out", metavar="FILE.json", help="write the full JSON report to a file")
    parser.add_argument("--markdown", metavar="FILE.md", help="write a Markdown summary")
    parser.add_argument("--episodes-csv", metavar="FILE.csv", help="write one row per episode")
    parser.add_argument("--seed", type=int, default=0, help="bootstrap seed (default 0)")
    parser.add_argument(
        "--n-resamples", type=int, default=1000, help="bootstrap resamples (default 1000)"
    )
    parser.add_argument(
        "--worst", type=int, default=10, help="how many worst episodes to list (default 10)"
    )
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Load, audit, print/write."""
    from calibra_engine.audit import audit_batch
    from calibra_engine.errors import OptionError

    if args.n_resamples < 10:
        raise OptionError(f"--n-resamples must be at least 10; got {args.n_resamples}")
    batch = load_with_progress(args, quiet=args.json)
    report = audit_batch(batch, rng=args.seed, n_resamples=args.n_resamples)
    if args.out:
        write_text_atomic(args.out, report.to_json() + "\n")
    if args.markdown:
        write_text_atomic(args.markdown, report.to_markdown(n_worst=args.worst))
    if args.episodes_csv:
        write_text_atomic(args.episodes_csv, report.episodes_csv())
    if args.json:
        sys.stdout.write(report.to_json() + "\n")
    else:
        from calibra_engine.cli.render import print_audit

        print_audit(report, n_worst=args.worst)
    return 0

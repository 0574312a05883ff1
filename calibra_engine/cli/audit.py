"""``calibra audit``: four-axis audit of a dataset with bootstrap CIs and per-episode verdicts."""

from __future__ import annotations

import argparse
import sys
from typing import TYPE_CHECKING

from calibra_engine.cli._common import (
    add_command,
    add_dataset_arguments,
    load_with_progress,
    write_text_atomic,
)

if TYPE_CHECKING:
    from calibra_engine.reports import DiagnosticReport

__all__ = ["register"]

HELP = "audit a dataset: timing, smoothness, coverage, task structure and faults"
EPILOG = """\
examples:
  calibra audit assets/demo
  calibra audit ../shared/datasets/g1_inspire_lerobot --out report.json --markdown report.md
  calibra audit data.hdf5 --json | jq '.summary'
  calibra audit mydata --episodes-csv episodes.csv
  calibra audit lerobot/pusht                  Hub id: local cache/--root first, else meta/+data/
  calibra audit big_dataset --max-memory 2GB   stream bounded chunks (LeRobot)
  calibra audit big_dataset --backend ray --address auto   per-chunk pass on a Ray cluster
  calibra audit libero_lerobot --control delta  actions are per-step offsets (0 = hold still)

exit codes: 0 audit ran (whatever it found), 2 the dataset or an option is unusable.
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``audit`` sub-command."""
    parser = add_command(commands, "audit", help=HELP, epilog=EPILOG)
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
    parser.add_argument(
        "--root",
        metavar="DIR",
        help="for a Hub id (org/name): a local copy, or a directory holding org/name/",
    )
    parser.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="stream the dataset in chunks to stay under SIZE (e.g. 2GB); LeRobot only",
    )
    parser.add_argument(
        "--backend",
        choices=("local", "ray"),
        default="local",
        help="where the chunked per-episode pass runs (ray: needs calibra[ray]; default local)",
    )
    parser.add_argument(
        "--address", help="Ray cluster address for --backend ray (default: a local Ray instance)"
    )
    parser.set_defaults(handler=run)


def _audit(args: argparse.Namespace) -> DiagnosticReport:
    """In-memory audit, or a streamed one when --max-memory or --backend ray is given."""
    from calibra_engine.errors import OptionError
    from calibra_engine.formats.hub import resolve_dataset_path

    if args.address and args.backend != "ray":
        raise OptionError("--address needs --backend ray")
    args.path = str(resolve_dataset_path(args.path, root=args.root))
    if args.max_memory is None and args.backend == "local":
        from calibra_engine.audit import audit_batch
        from calibra_engine.audit.run import tree_search_import_beside

        with tree_search_import_beside(args.path, format=args.format):
            batch = load_with_progress(args, quiet=args.json)
            return audit_batch(batch, rng=args.seed, n_resamples=args.n_resamples)
    from calibra_engine.audit.streaming import (
        DEFAULT_MAX_MEMORY_BYTES,
        audit_streaming,
        open_source,
        parse_memory,
    )

    map_chunks = None
    if args.backend == "ray":
        from calibra_engine.audit.distributed import ray_map_chunks

        map_chunks = ray_map_chunks(address=args.address)
    source = open_source(
        args.path,
        format=args.format,
        action_key=args.action_key,
        state_key=args.state_key,
        control=args.dataset_control,
    )
    return audit_streaming(
        source,
        rng=args.seed,
        n_resamples=args.n_resamples,
        max_memory_bytes=parse_memory(args.max_memory or DEFAULT_MAX_MEMORY_BYTES),
        map_chunks=map_chunks,
        backend=args.backend,
    )


def _warn_ratio_rule() -> None:
    """A warning on stderr while the claims outnumber their profiled reference datasets.

    The rule of :func:`calibra_engine.predict.certify.ratio_rule_problem`, checked here
    without importing ``calibra_engine.predict`` (its package imports the whole predictor:
    ~0.1-0.3 s of every audit).
    """
    from calibra_engine.claims import load_claims, load_profiles
    from calibra_engine.claims.evidence import check_ratio_rule
    from calibra_engine.errors import ClaimError

    try:
        check_ratio_rule(load_claims(), load_profiles())
    except ClaimError as err:
        sys.stderr.write(f"calibra: warning: {err}\n")


def run(args: argparse.Namespace) -> int:
    """Load, audit, print/write."""
    from calibra_engine.errors import OptionError

    if args.n_resamples < 10:
        raise OptionError(f"--n-resamples must be at least 10; got {args.n_resamples}")
    _warn_ratio_rule()
    report = _audit(args)
    text = report.to_json() + "\n" if args.out or args.json else ""
    if args.out:
        write_text_atomic(args.out, text)
    if args.markdown:
        write_text_atomic(args.markdown, report.to_markdown(n_worst=args.worst))
    if args.episodes_csv:
        write_text_atomic(args.episodes_csv, report.episodes_csv())
    if args.json:
        sys.stdout.write(text)
    else:
        from calibra_engine.cli.render import print_audit

        print_audit(report, n_worst=args.worst)
    return 0

"""``calibra prune``: pick the coreset worth training on, write the list, optionally a filtered copy."""

from __future__ import annotations

import argparse
import sys

from calibra_engine.cli._common import add_command, add_dataset_arguments, load_with_progress
from calibra_engine.coreset.strategies import STRATEGIES

__all__ = ["parse_keep", "register"]

HELP = "select a coreset: quality filter + diversity; write the list or a filtered copy"
EPILOG = """\
examples:
  calibra prune assets/demo --keep 0.3 --out coreset.json
  calibra prune mydata --keep 200 --out coreset.csv --strategy kcenter
  calibra prune mydata --keep 0.5 --export-dataset mydata_coreset
  calibra prune mydata --embeddings episode_embeddings.npy --json | jq '.selected'
  calibra prune mydata --keep 0.3 --keep-episodes 3,7 --drop-episodes 10-14 --out c.json
  calibra prune mydata --marks ~/.calibra/inspector/marks/<id>.json --out c.json

--keep: a fraction in (0, 1] of all episodes (0.3, 1.0) or a count (30); "1" is one episode.
A fraction rounds half up (0.5 of 9 episodes keeps 5), the same rule as the inspector's.
Manual marks (source episode numbers): a kept episode is selected first and counts against
the budget; a dropped one is rejected with reason "manual". --marks reads the JSON file the
inspector saves ({"keep": [...], "drop": [...]}); it combines with the two lists.
strategies and the auto rule: docs/prune.md.
exit codes: 0 selection written, 2 the dataset or an option is unusable.
"""


def parse_keep(text: str) -> float | int:
    """``--keep`` value (:func:`calibra_engine.coreset.keep.parse_keep`) for argparse."""
    from calibra_engine.coreset.keep import parse_keep as parse
    from calibra_engine.errors import OptionError

    try:
        return parse(text)
    except OptionError as err:
        raise argparse.ArgumentTypeError(str(err)) from err


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``prune`` sub-command."""
    parser = add_command(commands, "prune", help=HELP, epilog=EPILOG)
    add_dataset_arguments(parser)
    parser.add_argument(
        "--keep", type=parse_keep, default=0.3, help="fraction or count to keep (default 0.3)"
    )
    parser.add_argument("--strategy", choices=STRATEGIES, default="calibra")
    parser.add_argument("--out", metavar="FILE", help="write the coreset list (.json or .csv)")
    parser.add_argument("--json", action="store_true", help="print the coreset JSON to stdout")
    parser.add_argument(
        "--seed", type=int, default=None, help="random start (and random strategy seed)"
    )
    kernel = parser.add_mutually_exclusive_group()
    kernel.add_argument("--exact", action="store_true", help="exact greedy permutation")
    kernel.add_argument("--approx", action="store_true", help="approximate greedy permutation")
    parser.add_argument("--embeddings", metavar="FILE.npy", help="N×D episode embeddings")
    parser.add_argument(
        "--pca-components", type=int, default=16, help="PCA components of the features (16)"
    )
    parser.add_argument(
        "--ldlj-policy",
        choices=("act", "diffusion", "bc-mlp", "vla"),
        help="stage 1 also rejects episodes less smooth than this policy tolerates "
        "(LDLJ, claim smoothness.ldlj; see docs/predict.md)",
    )
    parser.add_argument("--export-dataset", metavar="DIR", help="write a filtered dataset copy")
    parser.add_argument("--force", action="store_true", help="replace a non-empty export DIR")
    parser.add_argument(
        "--keep-episodes", metavar="LIST", help="always keep these episodes (3,5,10-12)"
    )
    parser.add_argument(
        "--drop-episodes", metavar="LIST", help="never keep these episodes (reason: manual)"
    )
    parser.add_argument(
        "--marks", metavar="FILE.json", help="keep/drop marks saved by the inspector"
    )
    parser.set_defaults(handler=run)


def _marks(args: argparse.Namespace) -> object:
    """The manual marks of ``--keep-episodes``, ``--drop-episodes`` and ``--marks``."""
    from calibra_engine.coreset.marks import Marks, load_marks, parse_episode_list

    marks = Marks(
        parse_episode_list(args.keep_episodes or "", option="--keep-episodes"),
        parse_episode_list(args.drop_episodes or "", option="--drop-episodes"),
    )
    return marks.merged(load_marks(args.marks)) if args.marks else marks


def _print_summary(args: argparse.Namespace, coreset: object, command: str | None) -> None:
    from rich.console import Console

    console = Console(highlight=False)
    console.print(f"[bold]calibra prune[/bold] {args.path}")
    plan, s = coreset.plan, coreset.summary
    console.print(f"  strategy: {plan.strategy} ({plan.strategy_reason})")
    capped = "" if s.n_selected == s.n_requested else f" (requested {s.n_requested})"
    by_hand = f"; {s.n_manual_keep} kept by hand" if s.n_manual_keep else ""
    console.print(f"  kept: {s.n_selected} of {s.n_episodes} episodes{capped}{by_hand}")
    for reason, count in s.rejected_by_reason.items():
        console.print(f"  rejected, {reason}: {count}")
    console.print(f"  k-center radius: {s.kcenter_radius:.4g} (feature units)")
    ratio = "n/a" if s.to_dict()["coverage_vs_random"] is None else f"{s.coverage_vs_random:.3f}"
    console.print(
        f"  coverage (mean distance to nearest kept): {s.coverage_mean_distance:.4g} vs random "
        f"{s.random_coverage_mean_distance:.4g} (ratio {ratio}; below 1 is better)"
    )
    if s.n_tail_starved:
        console.print(
            f"  [yellow]{s.n_tail_starved} filtered episodes lie outside the k-center radius "
            "(the quality filter leaves that tail uncovered)[/yellow]"
        )
    if command:
        console.print("  LeRobot equivalent (deletes the rest):")
        console.print(f"    {command}", soft_wrap=True)


def run(args: argparse.Namespace) -> int:
    """Load, audit, select (one engine call), write."""
    import json

    from calibra_engine.audit import audit_batch
    from calibra_engine.coreset.api import select_coreset
    from calibra_engine.coreset.features import load_embeddings
    from calibra_engine.coreset.keep import n_for_keep

    batch = load_with_progress(args, quiet=args.json)
    n_for_keep(args.keep, batch.n_episodes)  # a bad --keep fails before the audit
    marks = _marks(args)
    embeddings = None
    if args.embeddings:
        embeddings = load_embeddings(args.embeddings, n_episodes=batch.n_episodes)
    coreset = select_coreset(
        batch, audit_batch(batch, dataset_metrics=False), keep=args.keep,
        strategy=args.strategy, marks=marks, embeddings=embeddings, seed=args.seed,
        method="exact" if args.exact else "approx" if args.approx else "auto",
        pca_components=args.pca_components, ldlj_policy=args.ldlj_policy,
    )  # fmt: skip
    document = coreset.document(dataset_path=args.path)
    n_kept = len(coreset.selection.selected)
    if args.out:
        written = coreset.write_list(args.out, dataset_path=args.path)
        sys.stderr.write(f"wrote the {n_kept} kept episode indices to {written}\n")
    if args.export_dataset:
        out_dir = coreset.export_dataset(args.path, batch, args.export_dataset, force=args.force)
        sys.stderr.write(
            f"wrote a copy of the dataset with the {n_kept} kept episodes to {out_dir}\n"
        )
    if args.json:
        sys.stdout.write(json.dumps(document, indent=2, allow_nan=False) + "\n")
    else:
        command = document["lerobot_delete_command"] if batch.source.format == "lerobot" else None
        _print_summary(args, coreset, command)
    return 0

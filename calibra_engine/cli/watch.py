"""``calibra watch``: score each episode as soon as it is saved, with advice for the operator."""

from __future__ import annotations

import argparse
import json
import sys

from calibra_engine.cli._common import add_command, add_control_argument

__all__ = ["register", "run"]

HELP = "score each new episode as it is recorded and tell the operator what to fix"
EPILOG = """\
examples:
  calibra watch ~/lerobot_data/my_task                 live verdict + advice per episode
  calibra watch recordings/ --log watch.jsonl          also append one JSON record per episode
  calibra watch /mnt/nfs/demos --poll --poll-interval-s 2   network file system: poll
  calibra watch recordings/ --once                     score what is there now and exit
  teleop_program | calibra watch --stream              JSON lines on stdin (docs/watch.md)

--policy is recorded in the log; the outcome predictor does not use it yet.
exit codes: 0 ok (whatever was found), 2 the directory or an option is unusable.
"""
SUMMARY_EVERY_N = 10


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``watch`` sub-command."""
    parser = add_command(commands, "watch", help=HELP, epilog=EPILOG)
    parser.add_argument("path", metavar="DIR", nargs="?", help="directory being recorded into")
    parser.add_argument(
        "--format",
        choices=("auto", "lerobot", "hdf5", "mcap"),
        default="auto",
        help="dataset format (default: detect once the first files appear)",
    )
    parser.add_argument("--action-key", help="column/key/topic holding the actions")
    parser.add_argument("--state-key", help="column/key/topic holding the state")
    add_control_argument(parser)
    parser.add_argument("--policy", help="target policy family (recorded in the log)")
    parser.add_argument("--log", metavar="FILE.jsonl", help="append one JSON record per episode")
    parser.add_argument("--json", action="store_true", help="print JSON records, not lines")
    parser.add_argument("--once", action="store_true", help="score what is on disk and exit")
    parser.add_argument("--stream", action="store_true", help="read JSON lines from stdin")
    parser.add_argument("--poll", action="store_true", help="poll instead of file events")
    parser.add_argument(
        "--poll-interval-s", type=float, default=1.0, help="polling interval (default 1 s)"
    )
    parser.add_argument(
        "--debounce-s",
        type=float,
        default=0.3,
        help="how long a file must stay unchanged before it is read (default 0.3 s)",
    )
    parser.set_defaults(handler=run)


def _printer(as_json: bool):
    def show(scored: object) -> None:
        text = json.dumps(scored.to_record(), allow_nan=False) if as_json else scored.line
        sys.stdout.write(text + "\n")
        sys.stdout.flush()

    return show


def _show_summary(summary: object, *, as_json: bool) -> None:
    from calibra_engine.watch.advice import summary_line

    if as_json:
        text = json.dumps({"summary": summary.to_dict()})
    else:
        text = "  " + summary_line(
            summary.n_episodes,
            summary.verdict_counts,
            summary.jerk_spike_rate,
            summary.jerk_spike_rate_ci95,
        )
    sys.stdout.write(text + "\n")
    sys.stdout.flush()


def _note(text: str) -> None:
    sys.stderr.write(f"calibra watch: {text}\n")
    sys.stderr.flush()


def _scan_progress(done: int, total: int) -> None:
    if total >= 200 and (done == total or done % max(1, total // 10) == 0):
        _note(f"scanning existing files: {done}/{total}")


def _check_options(args: argparse.Namespace) -> None:
    from calibra_engine.errors import OptionError

    if args.stream == (args.path is not None):
        raise OptionError("give either a DIR to watch or --stream (JSON lines on stdin), not both")
    if args.poll_interval_s <= 0 or args.debounce_s < 0:
        raise OptionError(
            f"--poll-interval-s must be > 0 and --debounce-s >= 0; found "
            f"{args.poll_interval_s} and {args.debounce_s}"
        )


def run(args: argparse.Namespace) -> int:
    """Watch a directory (or stdin) until interrupted; print one line per episode."""
    _check_options(args)
    if args.stream:
        return _run_stream(args)
    from calibra_engine.watch import Watcher, WatchOptions

    options = WatchOptions(
        debounce_s=args.debounce_s, poll=args.poll, poll_interval_s=args.poll_interval_s
    )
    watcher = Watcher(
        args.path,
        format=args.format,
        action_key=args.action_key,
        state_key=args.state_key,
        control=args.dataset_control,
        log=args.log,
        policy=args.policy,
        options=options,
    )
    watcher.on_message(_note)
    show = _printer(args.json)
    n_shown = 0

    def on_episode(scored: object) -> None:
        # the running summary is printed as the episodes are scored, so each one says how
        # far the scan got; --once prints only the final one
        nonlocal n_shown
        show(scored)
        n_shown += 1
        if not args.once and n_shown % SUMMARY_EVERY_N == 0:
            _show_summary(watcher.summary(), as_json=args.json)

    watcher.on_episode(on_episode)
    try:
        for _ in watcher.episodes(once=args.once, progress=_scan_progress):
            pass
    except KeyboardInterrupt:
        _note("stopped")
    finally:
        watcher.close()
    if args.once or n_shown % SUMMARY_EVERY_N or n_shown == 0:  # not just printed
        _show_summary(watcher.summary(), as_json=args.json)
    return 0


def _run_stream(args: argparse.Namespace) -> int:
    from calibra_engine.watch import EpisodeLog, StreamScorer

    scorer = StreamScorer(policy=args.policy, control=args.dataset_control)
    log = EpisodeLog(args.log) if args.log else None
    show = _printer(args.json)
    n_shown = 0
    try:
        for line_number, text in enumerate(sys.stdin, start=1):
            result = scorer.feed(text, line_number=line_number)
            if isinstance(result, str):
                _note(result)
            elif result is not None:
                show(result)
                if log is not None:
                    log.append(result.to_record())
                n_shown += 1
                if n_shown % SUMMARY_EVERY_N == 0:
                    _show_summary(scorer.scorer.summary(), as_json=args.json)
    except KeyboardInterrupt:
        _note("stopped")
    finally:
        if log is not None:
            log.close()
    _show_summary(scorer.scorer.summary(), as_json=args.json)
    return 0

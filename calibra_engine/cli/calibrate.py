"""``calibra calibrate``: refit the predictor's penalty weights from recorded outcomes (NNLS)."""

from __future__ import annotations

import argparse
import sys

from calibra_engine.cli._common import add_command
from calibra_engine.cli._scoring import POLICY_CHOICES

__all__ = ["register"]

HELP = "refit penalty weights from >= 10 recorded outcomes (non-negative least squares)"
EPILOG = """\
examples:
  calibra calibrate --policy act
  calibra calibrate                 every policy with at least 10 recorded outcomes

Both errors are held out: the default weights are fitted to nothing; the refit is scored
leave-one-out (each outcome predicted by weights fitted on the others).
Weights are stored versioned in $CALIBRA_HOME/outcomes.sqlite; calibra predict uses the
latest version (--weights default|latest|VERSION).
"""


def register(commands: argparse._SubParsersAction) -> None:
    """Add the ``calibrate`` sub-command."""
    parser = add_command(commands, "calibrate", help=HELP, epilog=EPILOG)
    parser.add_argument("--policy", choices=POLICY_CHOICES, help="default: every eligible one")
    parser.set_defaults(handler=run)


def run(args: argparse.Namespace) -> int:
    """Fit, store, report leave-one-out error before/after."""
    from calibra_engine.claims import load_claims
    from calibra_engine.predict.calibrate import (
        MIN_OUTCOMES,
        NotEnoughOutcomesError,
        calibrate_store,
    )
    from calibra_engine.predict.store import OutcomeStore

    store = OutcomeStore()
    claims = load_claims()
    policies = [args.policy] if args.policy else list(POLICY_CHOICES)
    if not args.policy:
        counts = {p: len(store.outcomes(policy=p)) for p in POLICY_CHOICES}
        policies = [p for p, n in counts.items() if n >= MIN_OUTCOMES]
        if not policies:
            found = ", ".join(f"{p}: {n}" for p, n in counts.items())
            raise NotEnoughOutcomesError(
                f"calibrate needs at least {MIN_OUTCOMES} recorded outcomes for a policy; "
                f"the store {store.path} has {found}"
            )
    for policy in policies:
        calibration, saved = calibrate_store(store, claims, policy=policy)
        c = calibration
        sys.stdout.write(
            f"{policy}: weights v{saved.version} from {c.n_outcomes} outcomes; held-out mean "
            f"absolute error (score points): default weights {c.loo_mae_before:.2f} (fitted "
            f"to nothing, so every outcome is held out), refit {c.loo_mae_after:.2f} "
            f"(leave-one-out)\n"
        )
        if c.recorded_mae is not None:
            sys.stdout.write(
                f"  predictions recorded before training: mean absolute error "
                f"{c.recorded_mae:.2f} over {c.n_recorded} outcome(s)\n"
            )
        for claim_id in sorted(calibration.weights):
            fitted = "fitted" if claim_id in calibration.fitted else "default (no signal)"
            sys.stdout.write(f"  {claim_id:42s} {calibration.weights[claim_id]:8.2f}  {fitted}\n")
    return 0

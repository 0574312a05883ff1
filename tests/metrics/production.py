"""Detector parameters at their production values, read from the claims (never typed here)."""

from __future__ import annotations

from calibra_engine.claims import load_claims

_CLAIMS = load_claims()


def _param(metric: str, name: str) -> float:
    return _CLAIMS.parameter(metric, name)


SPIKES = {
    "spike_magnitude": _param("jerk_spike_rate", "spike_magnitude"),
    "own_steps": _param("jerk_spike_rate", "impulse_own_steps"),
}
JUMPS = {"jump_speed": _param("velocity_discontinuity_rate", "jump_speed")}
FROZEN = {
    "min_steps": int(_param("frozen_rate", "min_steps")),
    "min_fraction": _param("frozen_rate", "min_fraction"),
}
ZEROED = {"min_steps": int(_param("zeroed_rate", "min_steps"))}
DEAD = {
    "moving_rate_min": _param("n_dead_dims", "moving_rate_min"),
    "min_episodes": int(_param("n_dead_dims", "min_episodes")),
}
IDLE = {"speed_threshold": _param("idle_rate", "idle_speed_steps")}
TEMPORAL = {"dropout_factor": _param("n_missing_steps", "dropout_factor")}
NEAR = {"near_threshold": _CLAIMS.for_metric("near_duplicate_distance").threshold}

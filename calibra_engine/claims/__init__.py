"""Claims: the falsifiable thresholds in ``claims/*.json``, their profiles and evidence.

:mod:`~calibra_engine.claims.registry` loads and validates the claim files and reference
profiles (its public names are re-exported here); :mod:`~calibra_engine.claims.evidence`
evaluates each claim's falsification rule on the profiles and derives its confidence.
"""

from calibra_engine.claims.registry import (
    PROFILE_SCHEMA_VERSION,
    Check,
    Claim,
    ClaimSet,
    Profile,
    claims_dir,
    load_claims,
    load_profiles,
    parse_profile,
    profiles_dir,
)

__all__ = [
    "PROFILE_SCHEMA_VERSION",
    "Check",
    "Claim",
    "ClaimSet",
    "Profile",
    "claims_dir",
    "load_claims",
    "load_profiles",
    "parse_profile",
    "profiles_dir",
]

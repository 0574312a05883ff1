"""The committed profiles equal a recomputation from the shared datasets (real data)."""

from __future__ import annotations

import pytest

from calibra_engine.audit import audit_batch
from calibra_engine.claims import load_claims, load_profiles
from calibra_engine.claims.profiles import claim_statistics, data_fingerprint
from calibra_engine.formats import load_dataset
from tests.conftest import shared_dataset

PROFILES = {p.name: p for p in load_profiles()}


def test_every_shared_dataset_is_profiled():
    # 4 LeRobot/MCAP real datasets + franka MCAP + 6 robosuite tasks (each its own profile)
    assert len(PROFILES) == 11
    assert sum(p.source["path"].startswith("robosuite_v1.0.1/") for p in PROFILES.values()) == 6
    assert {p.dataset_class for p in PROFILES.values()} == {"real", "sim"}


@pytest.mark.real_data
@pytest.mark.parametrize("name", sorted(PROFILES))
def test_profile_statistics_recompute(name: str):
    profile = PROFILES[name]
    path = shared_dataset(profile.source["path"])
    batch = load_dataset(path)
    claims = load_claims()
    report = audit_batch(batch, claims=claims, rng=0, n_resamples=10)
    assert data_fingerprint(batch) == profile.data_fingerprint
    recomputed = claim_statistics(report, claims)
    for claim_id, stats in recomputed.items():
        committed = profile.claim_statistics[claim_id]
        # flag counts are exact; the CIs are bootstrap (different resample count): skipped
        assert stats["n_flagged"] == committed["n_flagged"], (name, claim_id)
        assert stats["flagged_episode_rate"] == committed["flagged_episode_rate"]
        assert stats["dataset_mean"] == pytest.approx(committed["dataset_mean"], nan_ok=True)

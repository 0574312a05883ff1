"""Readable traces: grouping by dimension names, legend names, spike placement."""

from __future__ import annotations

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from inspector.trace_groups import MAX_LINES, group_dimensions, short_names
from inspector.traces import jerk_units, spike_scores

G1_JOINTS = ("ShoulderPitch", "ShoulderRoll", "ShoulderYaw", "Elbow", "WristRoll", "WristPitch")
G1_FINGERS = ("Pinky", "Ring", "Middle", "Index", "ThumbBend", "ThumbRotation")
G1_NAMES = (
    *(f"kLeft{j}" for j in (*G1_JOINTS, "WristYaw")),
    *(f"kRight{j}" for j in (*G1_JOINTS, "WristYaw")),
    *(f"kLeftHand{f}" for f in G1_FINGERS),
    *(f"kRightHand{f}" for f in G1_FINGERS),
)


def test_g1_splits_into_arms_and_hands_with_short_legend_names():
    groups = group_dimensions(G1_NAMES, 26)
    assert [(g.label, len(g.dims)) for g in groups] == [
        ("left arm", 7), ("right arm", 7), ("left hand", 6), ("right hand", 6),
    ]  # fmt: skip
    hand = groups[2]
    assert short_names([G1_NAMES[d] for d in hand.dims]) == list(G1_FINGERS)
    assert short_names([G1_NAMES[d] for d in groups[0].dims])[0] == "ShoulderPitch"


def test_bimanual_numbered_arms_and_a_gripper():
    bimanual = [f"arm{a}_j{j}" for a in (1, 2) for j in range(1, 7)]
    assert [g.label for g in group_dimensions(bimanual, 12)] == ["arm 1", "arm 2"]
    so101 = ["shoulder_pan.pos", "shoulder_lift.pos", "elbow_flex.pos", "wrist_flex.pos",
             "wrist_roll.pos", "gripper.pos"]  # fmt: skip
    groups = group_dimensions(so101, 6)
    assert [(g.label, g.dims) for g in groups] == [("arm", (0, 1, 2, 3, 4)), ("gripper", (5,))]
    # no common prefix, or only a number left after it: legend names stay whole
    assert short_names(so101[:5]) == so101[:5]
    assert short_names(["joint_1.pos", "joint_2.pos"]) == ["joint_1.pos", "joint_2.pos"]


def test_unnamed_dimensions_fall_back_to_balanced_chunks():
    groups = group_dimensions([f"action_{i}" for i in range(20)], 20)
    assert [len(g.dims) for g in groups] == [7, 7, 6]
    assert groups[0].label == "dims 0–6"
    big = group_dimensions([f"kLeftHandF{i}" for i in range(18)], 18)
    assert [len(g.dims) for g in big] == [6, 6, 6]
    assert big[0].label == "left hand (1/3)"


@given(
    st.lists(
        st.sampled_from(["kLeftElbow", "right_gripper", "x", "arm2_j1", "thumb", "", "q_0"]),
        min_size=0,
        max_size=40,
    )
)
def test_groups_cover_every_dimension_once_with_at_most_eight_lines(names):
    groups = group_dimensions(names, len(names))
    dims = sorted(d for g in groups for d in g.dims)
    assert dims == list(range(len(names)))
    assert all(1 <= len(g.dims) <= MAX_LINES for g in groups)
    assert len({g.slug for g in groups}) == len(groups)  # one entity per group


def test_spike_is_placed_on_the_dimension_that_jumped():
    rng = np.random.default_rng(0)
    values = np.cumsum(rng.normal(0, 1e-3, (200, 4)), axis=0)
    values[:, 3] *= 100.0  # large units alone must not win
    values[120:, 1] += 0.05  # a step in dimension 1 at 120
    scores = spike_scores(jerk_units(values), np.array([120]))
    assert scores.shape == (1, 4)
    assert int(np.argmax(scores[0])) == 1

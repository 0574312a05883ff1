"""Readable traces: a dataset's dimensions grouped by their names into plots of at most 8 lines.

A 26-D action in one plot is unreadable and its legend covers the data. The dimension names
a dataset declares carry its structure (``kLeftShoulderPitch`` … ``kRightHandPinky``,
``arm1_j1`` … ``arm2_j6``, ``shoulder_pan.pos`` … ``gripper.pos``), so names are split into
words and each dimension is keyed by side (left / right), limb instance (``arm 1``) and body
part (arm, hand, gripper). Groups keep the dataset's order. When no name carries such a word
(``action_0`` …) the dimensions are cut into consecutive chunks; a group larger than
:data:`MAX_LINES` is cut the same way. Eight lines is the most a categorical palette keeps
distinguishable (Tableau-10 minus the two colours the overlays use) and keeps a legend short.
"""

from __future__ import annotations

import itertools
import re
from dataclasses import dataclass

__all__ = ["MAX_LINES", "TraceGroup", "group_dimensions", "short_names"]

MAX_LINES = 8
_SIDES = {"left": "left", "l": "left", "right": "right", "r": "right"}
_HAND = {"hand", "finger", "fingers", "thumb", "index", "middle", "ring", "pinky", "little"}
_GRIPPER = {"gripper", "grip", "claw", "jaw", "grasp"}
_ARM = {"arm", "shoulder", "elbow", "wrist", "joint", "j", "waist", "torso", "base", "pan"}
_ARM |= {"lift", "flex", "roll", "pitch", "yaw", "forearm"}
_LIMBS = {"arm", "hand", "leg", "gripper"}
_WORD = re.compile(r"[A-Z]+(?![a-z])|[A-Z]?[a-z]+|\d+")


@dataclass(frozen=True)
class TraceGroup:
    """One plot's worth of dimensions.

    Attributes
    ----------
    label : str
        What the user sees (``left arm``, ``gripper``, ``dims 8–15``).
    slug : str
        Entity path part (``left_arm``).
    dims : tuple of int
        Column indices into the action (or state) array, in dataset order.
    """

    label: str
    slug: str
    dims: tuple[int, ...]


def _words(name: str) -> list[str]:
    return [w.lower() for w in _WORD.findall(name)]


def _key(name: str) -> tuple[str, str, str]:
    """(side, limb instance, part) of one dimension name; empty strings when not found."""
    words = _words(name)
    side = next((_SIDES[w] for w in words[:3] if w in _SIDES), "")
    instance = ""
    for word, following in itertools.pairwise(words):
        if word in _LIMBS and following.isdigit():
            instance = f"{word} {following}"
            break
    part = ""
    if any(w in _GRIPPER for w in words):
        part = "gripper"
    elif any(w in _HAND for w in words):
        part = "hand"
    elif any(w in _ARM for w in words):
        part = "arm"
    if instance and part == instance.split()[0]:
        part = ""
    return side, instance, part


def _slug(label: str) -> str:
    return re.sub(r"[^a-z0-9]+", "_", label.lower()).strip("_") or "dims"


def _chunks(label: str, dims: list[int]) -> list[TraceGroup]:
    if len(dims) <= MAX_LINES:
        return [TraceGroup(label, _slug(label), tuple(dims))]
    n_parts = -(-len(dims) // MAX_LINES)
    size = -(-len(dims) // n_parts)  # balanced: 26 → 7+7+6+6 rather than 8+8+8+2
    parts = [dims[i : i + size] for i in range(0, len(dims), size)]
    return [
        TraceGroup(f"{label} ({k}/{n_parts})", _slug(f"{label} {k}"), tuple(p))
        for k, p in enumerate(parts, start=1)
    ]


def group_dimensions(names: tuple[str, ...] | list[str], n_dims: int) -> list[TraceGroup]:
    """Group ``n_dims`` dimensions named ``names`` into plots of at most :data:`MAX_LINES`.

    Parameters
    ----------
    names : sequence of str
        One name per dimension (shorter or empty: missing names count as unnamed).
    n_dims : int

    Returns
    -------
    list of TraceGroup
        Covering every dimension exactly once, in dataset order of first appearance.
    """
    names = list(names)[:n_dims] + [""] * max(0, n_dims - len(names))
    keys = [_key(n) for n in names]
    if not any(any(k) for k in keys):
        dims = list(range(n_dims))
        size = -(-n_dims // max(1, -(-n_dims // MAX_LINES))) if n_dims else 1
        return [
            TraceGroup(
                f"dims {a}–{min(a + size, n_dims) - 1}", f"dims_{a}", tuple(dims[a : a + size])
            )
            for a in range(0, n_dims, size)
        ]
    order: dict[tuple[str, str, str], list[int]] = {}
    for dim, key in enumerate(keys):
        order.setdefault(key, []).append(dim)
    groups: list[TraceGroup] = []
    for (side, instance, part), dims in order.items():
        label = " ".join(w for w in (side, instance, part) if w) or "other"
        groups.extend(_chunks(label, dims))
    return groups


def short_names(names: tuple[str, ...] | list[str]) -> list[str]:
    """``names`` without the prefix they all share, cut at a word boundary (for legends).

    ``kLeftHandPinky, kLeftHandRing`` → ``Pinky, Ring``; one name, names sharing no prefix,
    or names whose rest would start with a digit (``joint_1.pos``) come back unchanged.
    """
    names = [str(n) for n in names]
    if len(names) < 2:
        return names
    prefix = names[0]
    for name in names[1:]:
        while not name.startswith(prefix):
            prefix = prefix[:-1]
    cut = len(prefix)
    while cut > 0 and not all(_boundary(n, cut) for n in names):
        cut -= 1
    out = [n[cut:].lstrip("_.-/ ") for n in names]
    # "joint_1.pos" → "1.pos" says less than the name: keep names whose rest is a number
    return out if all(o and not o[0].isdigit() for o in out) else names


def _boundary(name: str, at: int) -> bool:
    """True when position ``at`` of ``name`` starts a new word."""
    if at >= len(name):
        return False
    before, here = name[at - 1], name[at]
    return (not before.isalnum()) or (here.isupper() and before.islower()) or not here.isalnum()

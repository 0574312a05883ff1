"""The one ``keep`` rule: how a retention value is written, read and turned into a count.

Used by ``calibra prune --keep``, the inspector's keep field and retention slider, and
:func:`calibra_engine.coreset.api.select_coreset`: one parser, one rounding rule.

- Written with a point or an exponent (``0.3``, ``1.0``, ``1e-1``): a fraction in (0, 1] of
  ALL episodes. Otherwise (``30``, ``1``): a count in [1, n_episodes].
- A fraction rounds half up, with a minimum of 1: 0.5 of 9 → 5, 0.3 of 55 → 17, 0.3 of 4 → 1.
"""

from __future__ import annotations

import math

from calibra_engine.errors import OptionError

__all__ = ["DEFAULT_KEEP", "Keep", "n_for_keep", "parse_keep"]

DEFAULT_KEEP = 0.3
Keep = float | int


def parse_keep(text: str) -> Keep:
    """A ``keep`` value from text: a fraction when written with a point or exponent, else a count.

    The range is checked against the dataset by :func:`n_for_keep`.

    Raises
    ------
    OptionError
        Not a number.
    """
    text = str(text).strip()
    try:
        if any(c in text for c in ".eE"):
            value = float(text)
            if not math.isfinite(value):
                raise ValueError(text)
            return value
        return int(text)
    except ValueError as err:
        raise OptionError(
            f"keep must be a fraction in (0, 1] or an episode count; found {text!r}"
        ) from err


def n_for_keep(keep: Keep, n_episodes: int) -> int:
    """Episode count for ``keep``: a fraction in (0, 1] of ``n_episodes`` or an int count.

    A fraction rounds half up with a minimum of 1 (0.3 of 55 → 17; 0.5 of 9 → 5; 0.3 of 4 → 1).

    Raises
    ------
    OptionError
        A fraction outside (0, 1], a count outside [1, n_episodes], or a bool.
    """
    import numpy as np

    if isinstance(keep, bool | np.bool_):
        raise OptionError(f"keep must be a fraction in (0, 1] or a count; found {keep!r}")
    if isinstance(keep, int | np.integer):
        if not 1 <= keep <= n_episodes:
            raise OptionError(
                f"keep must be a count in [1, {n_episodes}] (the dataset's episodes) or a "
                f"fraction in (0, 1]; found {keep}"
            )
        return int(keep)
    keep = float(keep)
    if not 0.0 < keep <= 1.0:
        raise OptionError(
            f"keep must be a fraction in (0, 1] or a count in [1, {n_episodes}]; found {keep:g}"
        )
    return max(1, min(n_episodes, math.floor(keep * n_episodes + 0.5)))

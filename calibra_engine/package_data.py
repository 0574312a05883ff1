"""Where the data that ships with calibra lives: the claims (with their profiles) and the demo.

The repository keeps them at the top level (``claims/``, ``assets/demo``); a wheel carries
them inside the package as ``calibra_engine/_data/claims`` and ``calibra_engine/_data/demo``
(the mapping is in ``pyproject.toml``). :func:`data_dir` finds the packaged copy with
:mod:`importlib.resources` and falls back to the source tree, so a wheel, an editable install
and a plain checkout on ``PYTHONPATH`` all resolve the same names.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from calibra_engine.errors import CalibraError

__all__ = ["data_dir", "demo_dir", "is_packaged"]

# name -> where the repository keeps it, relative to the repository root
_SOURCE_TREE = {"claims": Path("claims"), "demo": Path("assets") / "demo"}


def data_dir(name: str) -> Path:
    """Directory of the shipped data set ``name`` (``"claims"`` or ``"demo"``).

    Parameters
    ----------
    name : {"claims", "demo"}
        Which shipped directory.

    Returns
    -------
    Path
        ``calibra_engine/_data/<name>`` inside an installed wheel; otherwise the repository's
        top-level copy (``claims/``, ``assets/demo``) next to the package. The directory may
        not exist (a source checkout without the demo); callers say so in their message.

    Raises
    ------
    CalibraError
        ``name`` is not a shipped data set, or the package is installed in a form that has
        no file-system path (a zip import).
    """
    packaged = _packaged(name)
    if packaged.is_dir():
        return packaged
    return Path(__file__).resolve().parents[1] / _SOURCE_TREE[name]


def is_packaged(name: str) -> bool:
    """True when ``name`` resolves to the installed package's copy, not to a checkout.

    Raises
    ------
    CalibraError
        As :func:`data_dir`.
    """
    return _packaged(name).is_dir()


def _packaged(name: str) -> Path:
    if name not in _SOURCE_TREE:
        raise CalibraError(f"unknown shipped data {name!r}; expected one of {sorted(_SOURCE_TREE)}")
    packaged = resources.files("calibra_engine").joinpath("_data", name)
    if not isinstance(packaged, Path):
        raise CalibraError(
            f"calibra is installed without a file-system path ({packaged}); install it as a "
            "regular wheel (pip install calibra), not as a zip"
        )
    return packaged


def demo_dir() -> Path:
    """Directory of the embedded demo dataset (LeRobot v3.0); see :func:`data_dir`."""
    return data_dir("demo")

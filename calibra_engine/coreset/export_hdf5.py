"""Filtered copies of robomimic / robosuite HDF5 files: kept demos copied with their attributes."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from calibra_engine.errors import DatasetError

__all__ = ["export_hdf5"]


def _filtered_masks(source_mask: object, target: object, kept: set[bytes]) -> None:
    """Copy robomimic ``mask/<split>`` lists of demo names, keeping only kept demos."""
    import h5py

    for name, dataset in source_mask.items():
        if not isinstance(dataset, h5py.Dataset):
            continue
        names = [
            n for n in dataset[()].tolist() if (n if isinstance(n, bytes) else n.encode()) in kept
        ]
        target.create_dataset(name, data=np.array(names, dtype=dataset.dtype))
        for key, value in dataset.attrs.items():
            target[name].attrs[key] = value


def export_hdf5(source: Path, staging: Path, kept_episode_index: NDArray[np.int64]) -> Path:
    """Write the kept ``data/demo_N`` groups of the HDF5 file ``source`` to ``staging``.

    Demos keep their names (``demo_N``, N = episode index) and every attribute and
    sub-dataset (``h5py`` group copy). File and ``data`` attributes are copied;
    ``data.attrs["total"]`` (robomimic's step count) is updated, ``mask/*`` demo lists are
    filtered, and other top-level groups are copied unchanged.

    Returns
    -------
    Path
        The written file, ``staging / source.name``.

    Raises
    ------
    DatasetError
        A kept episode has no ``data/demo_N`` group in ``source``.
    """
    import h5py

    target_path = staging / source.name
    names = [f"demo_{int(e)}" for e in kept_episode_index.tolist()]
    with h5py.File(source, "r") as src, h5py.File(target_path, "w") as dst:
        missing = [n for n in names if n not in src["data"]]
        if missing:
            raise DatasetError(
                f"expected groups data/{missing[0]} in {source.name}; found "
                f"{sorted(src['data'].keys())[:10]}",
                path=source,
            )
        for key, value in src.attrs.items():
            dst.attrs[key] = value
        data = dst.create_group("data")
        for key, value in src["data"].attrs.items():
            data.attrs[key] = value
        total = 0
        for name in names:
            src.copy(src["data"][name], data, name=name)
            total += int(src["data"][name].attrs.get("num_samples", 0))
        if "total" in data.attrs:
            data.attrs["total"] = total
        for key in src:
            if key == "data":
                continue
            if key == "mask" and isinstance(src[key], h5py.Group):
                _filtered_masks(src[key], dst.create_group("mask"), {n.encode() for n in names})
            else:
                src.copy(src[key], dst, name=key)
    return target_path

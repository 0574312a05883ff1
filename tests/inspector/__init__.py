"""Tests of the inspector (panel logic, Rerun streams, CLI, headless browser).

Helpers here read back what was logged: a recording's memory sink is drained to an ``.rrd``
and read with :class:`rerun.chunk.RrdReader`, chunk by chunk in logging order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np


def read_rrd(path: Path) -> list[tuple[str, object]]:
    """(entity path, pyarrow RecordBatch) of every chunk in ``path``, in logging order."""
    from rerun.chunk import RrdReader

    return [(c.entity_path, c.to_record_batch()) for c in RrdReader(path).stream().to_chunks()]


def drain(memory, path: Path) -> list[tuple[str, object]]:
    """Write a MemoryRecording's pending bytes to ``path`` and read them back."""
    path.write_bytes(memory.drain_as_bytes())
    return read_rrd(path)


def column(batch, name: str) -> np.ndarray:
    """All values of a component column, every list level flattened (``Points2D:class_ids``)."""
    import pyarrow as pa

    values = batch.column(name)
    while (
        pa.types.is_list(values.type)
        or pa.types.is_large_list(values.type)
        or (pa.types.is_fixed_size_list(values.type))
    ):
        values = values.flatten()
    return np.asarray(values.to_numpy(zero_copy_only=False))


def chunks_of(chunks, entity: str, component: str) -> list[np.ndarray]:
    """Values of ``component`` in every chunk of ``entity`` that has it, in order."""
    return [
        column(batch, component)
        for path, batch in chunks
        if path == entity and component in batch.schema.names
    ]


def rows_of(chunks, entity: str, component: str) -> list[np.ndarray]:
    """Values of ``component`` row by row (one row per ``log`` call) over the chunks of ``entity``."""
    import pyarrow as pa

    out = []
    for path, batch in chunks:
        if path != entity or component not in batch.schema.names:
            continue
        for i in range(batch.num_rows):
            one = pa.RecordBatch.from_arrays([batch.column(component).slice(i, 1)], [component])
            out.append(column(one, component))
    return out


def trace_chunks(chunks, root: str, channel: str) -> dict[str, np.ndarray]:
    """Scalars of every trace group of ``channel`` under ``root`` (``/episodes/7``), by group.

    Groups are the entities ``<root>/<channel>/<group>``; their overlays (spike markers, flag
    bands) are children and are not included.
    """
    prefix = f"{root}/{channel}/"
    out: dict[str, list[np.ndarray]] = {}
    for path, batch in chunks:
        group = path[len(prefix) :]
        if path.startswith(prefix) and "/" not in group and "Scalars:scalars" in batch.schema.names:
            out.setdefault(group, []).append(column(batch, "Scalars:scalars"))
    return {group: np.concatenate(parts) for group, parts in out.items()}


def blueprint_views(blueprint, path: Path) -> dict[str, dict[str, object]]:
    """Views of a blueprint by display name: ``origin``, ``kind`` and ``bounds`` ((x0, x1), (y0, y1))
    of 2-D views, read back from a saved ``.rbl``; plus ``"/time_panel"`` with its ``fps``."""
    from rerun.chunk import RrdReader

    blueprint.save("calibra_test", path)
    reader = RrdReader(path)
    by_view: dict[str, dict[str, object]] = {}
    for chunk in reader.stream(store=reader.blueprints()[0]).to_chunks():
        batch, entity = chunk.to_record_batch(), chunk.entity_path
        names = batch.schema.names
        view = entity.split("/")[2] if entity.startswith("/view/") else entity
        info = by_view.setdefault(view, {})
        if "ViewBlueprint:display_name" in names:
            info["name"] = str(column(batch, "ViewBlueprint:display_name")[0])
            info["origin"] = str(column(batch, "ViewBlueprint:space_origin")[0])
            info["kind"] = str(column(batch, "ViewBlueprint:class_identifier")[0])
        if "VisualBounds2D:range" in names:
            ranges = batch.column("VisualBounds2D:range").flatten()
            info["bounds"] = tuple(
                tuple(float(v) for v in ranges.field(axis)[0].as_py()) for axis in (0, 1)
            )
        if "TimePanelBlueprint:fps" in names:
            info["fps"] = float(column(batch, "TimePanelBlueprint:fps")[0])
    out = {str(v["name"]): v for v in by_view.values() if "name" in v}
    out["/time_panel"] = by_view.get("/time_panel", {})
    return out

"""The embedding as a clickable viser point cloud (clicking a point picks its episode)."""

from __future__ import annotations

import numpy as np
import viser
from numpy.typing import NDArray

__all__ = ["EmbeddingCloud", "nearest_to_ray", "scene_points"]


def scene_points(
    pca_2d: NDArray[np.float64] | None, pca_3d: NDArray[np.float64] | None
) -> NDArray[np.float64] | None:
    """3-D points for the scene, (n, 3): the 3-D PCA if finite somewhere, else 2-D at z = 0.

    Non-finite rows stay NaN: they are episodes without features, which the cloud does not
    draw (never at the origin) and the Rerun views list in their "Not in the embedding" note.
    """
    for coordinates in (pca_3d, pca_2d):
        if coordinates is None or not np.isfinite(coordinates).all(axis=1).any():
            continue
        points = np.zeros((coordinates.shape[0], 3), dtype=np.float64)
        points[:, : coordinates.shape[1]] = coordinates
        points[~np.isfinite(points).all(axis=1)] = np.nan
        return points
    return None


def nearest_to_ray(
    points: NDArray[np.float64],
    origin: tuple[float, float, float],
    direction: tuple[float, float, float],
    *,
    max_distance: float,
) -> int | None:
    """Row of ``points`` (n, 3) closest to the ray, or None if none is within ``max_distance``.

    Distance is perpendicular to the ray; points behind the origin are ignored.
    """
    o = np.asarray(origin, dtype=np.float64)
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    rel = points - o
    along = rel @ d
    perpendicular = np.linalg.norm(rel - along[:, None] * d, axis=1)
    perpendicular[along < 0] = np.inf
    best = int(np.argmin(perpendicular))
    return best if perpendicular[best] <= max_distance else None


class EmbeddingCloud:
    """The episodes' PCA coordinates drawn in the viser scene, with a highlight marker."""

    def __init__(self, server: viser.ViserServer) -> None:
        self._server = server
        self._cloud: viser.PointCloudHandle | None = None
        self._marker: viser.IcosphereHandle | None = None
        self.points: NDArray[np.float64] | None = None
        self.drawn: NDArray[np.int64] = np.zeros(0, dtype=np.int64)  # positions with a point
        self.point_size = 0.1

    def show(self, points: NDArray[np.float64] | None, colors: NDArray[np.uint8]) -> None:
        """Replace the cloud (None removes it)."""
        for handle in (self._cloud, self._marker):
            if handle is not None:
                handle.remove()
        self._cloud = self._marker = None
        self.points = points
        if points is None:
            self.drawn = np.zeros(0, dtype=np.int64)
            return
        self.drawn = np.flatnonzero(np.isfinite(points).all(axis=1))
        shown = points[self.drawn]
        extent = (float(np.ptp(shown, axis=0).max()) if shown.size else 0.0) or 1.0
        self.point_size = 0.015 * extent
        self._cloud = self._server.scene.add_point_cloud(
            "/embedding", points=shown.astype(np.float32), colors=colors[self.drawn],
            point_size=self.point_size, point_shape="circle", precision="float32",
        )  # fmt: skip

    def recolor(self, colors: NDArray[np.uint8]) -> None:
        """New colours (n_episodes, 3) for the same points."""
        if self._cloud is not None:
            self._cloud.colors = colors[self.drawn]

    def highlight(self, position: int) -> None:
        """Put the marker on the point of episode ``position`` (none when it has no point)."""
        if self._marker is not None:
            self._marker.remove()
            self._marker = None
        if self.points is None or not np.isfinite(self.points[position]).all():
            return
        self._marker = self._server.scene.add_icosphere(
            "/embedding_pick", radius=1.5 * self.point_size, color=(20, 20, 20),
            position=tuple(float(v) for v in self.points[position]),
        )  # fmt: skip

    def pick(self, origin: tuple, direction: tuple) -> int | None:
        """Episode position under a click ray, or None."""
        if self.points is None or self.drawn.size == 0:
            return None
        row = nearest_to_ray(
            self.points[self.drawn], origin, direction, max_distance=2.0 * self.point_size
        )
        return None if row is None else int(self.drawn[row])

"""A uniform grid over a programmed polyline, for the segments near each of many points.

``fircnc report --log`` measures every logged sample against the whole program: a log carries
no timing to say which moves are under way. Each segment is entered in the cells of points
spaced at most half a cell along it; a point's candidates are the segments entered in its cell
and the 26 around it. Any point of a segment lies within a quarter cell of one of its entered
points, so a segment that comes within ``REACH`` (3/4) of a cell of the point is among its
candidates: where the nearest candidate lies that near, it is the nearest segment of the whole
path (and so is every segment tied with it). Units: mm. No I/O.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fircnc.rows import row_norm

REACH = 0.75  # of a cell: candidates are complete within this distance of the point
CELL_LENGTHS = 2.0  # the finest cell is this many times the median segment length,
CELL_MOST = 0.5  # mm, at most this (passes close side by side: few of them in 27 cells),
CELL_MIN = 1e-3  # mm, and at least this
CELL_SHARE = 1e-4  # and at least this share of the path's extent (fewer than 10^4 cells a side)
COARSER = 4.0  # each coarser grid's cell is this many times the last
_NEIGHBOURS = np.stack(np.meshgrid(*(np.arange(-1, 2),) * 3, indexing="ij"), axis=-1).reshape(-1, 3)


@dataclass(frozen=True)
class PathGrid:
    """Segments of a polyline entered in grid cells: ``cell`` mm the cell size, ``origin`` (3)
    mm the corner of cell (0, 0, 0), ``shape`` (3) cells a side, ``keys`` (E) the sorted cell
    keys of the entries and ``segments`` (E) their segment indices."""

    cell: float
    origin: np.ndarray
    shape: np.ndarray
    keys: np.ndarray
    segments: np.ndarray

    def candidates(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(point, segment) pairs, grouped by point in order: the segments entered in the 27 cells
        around each of ``points`` (N, 3, mm); a segment may appear more than once, in any order."""
        index = np.floor((points - self.origin) / self.cell).astype(np.int64)
        keys = cell_keys(index[:, None, :] + _NEIGHBOURS[None], self.shape).ravel()
        lo = np.searchsorted(self.keys, keys, side="left")
        hi = np.where(keys >= 0, np.searchsorted(self.keys, keys, side="right"), lo)
        counts = hi - lo
        total = int(counts.sum())
        owner = np.repeat(np.arange(len(keys)) // len(_NEIGHBOURS), counts)
        entry = np.repeat(lo - (np.cumsum(counts) - counts), counts) + np.arange(total)
        return owner, self.segments[entry]


def cell_keys(index: np.ndarray, shape: np.ndarray) -> np.ndarray:
    """Keys of integer cell indices (..., 3) in a grid of ``shape`` (3) cells; -1 outside it."""
    inside = ((index >= 0) & (index < shape)).all(axis=-1)
    return np.where(inside, index[..., 0] + shape[0] * (index[..., 1] + shape[1] * index[..., 2]), -1)


def finest_cell(tip: np.ndarray) -> float:
    """The finest grid's cell (mm) for the polyline through ``tip`` (M+1, 3, mm): about
    :data:`CELL_LENGTHS` median segment lengths, within :data:`CELL_MIN` and :data:`CELL_MOST`
    (and :func:`path_grid`'s least)."""
    length = row_norm(np.diff(tip, axis=0))
    moving = length[length > 0]
    return max(min(CELL_LENGTHS * float(np.median(moving)) if len(moving) else 0.0, CELL_MOST), CELL_MIN)


def extent(tip: np.ndarray) -> float:
    """The largest side (mm) of the polyline's bounding box."""
    return float((tip.max(axis=0) - tip.min(axis=0)).max())


def path_grid(tip: np.ndarray, cell: float) -> PathGrid:
    """The grid of cells ``cell`` mm (at least :data:`CELL_SHARE` of the extent) of the polyline
    through ``tip`` (M+1, 3, mm), each segment entered at points spaced at most half a cell
    along it (both ends included)."""
    a, b = tip[:-1], tip[1:]
    length = row_norm(b - a)
    low, high = tip.min(axis=0), tip.max(axis=0)
    cell = max(cell, CELL_SHARE * extent(tip))
    origin = low - cell
    shape = (np.floor((high - origin) / cell).astype(np.int64) + 2)
    steps = np.ceil(length / (0.5 * cell)).astype(np.int64) + 1  # points a segment is entered at
    segment = np.repeat(np.arange(len(a)), steps)
    share = (np.arange(int(steps.sum())) - np.repeat(np.cumsum(steps) - steps, steps)) / np.maximum(steps - 1, 1)[segment]
    points = a[segment] + share[:, None] * (b - a)[segment]
    keys = cell_keys(np.floor((points - origin) / cell).astype(np.int64), shape)
    order = np.lexsort((segment, keys))
    keys, segment = keys[order], segment[order]
    first = np.concatenate([[True], (keys[1:] != keys[:-1]) | (segment[1:] != segment[:-1])])
    return PathGrid(cell, origin, shape, keys[first], segment[first])  # each segment once per cell

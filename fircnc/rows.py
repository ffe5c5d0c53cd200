"""Row-wise vector operations on (..., 3) arrays, without the general-axis overhead of
``np.cross``, ``np.linalg.norm`` and reductions over a short last axis (several times faster
on the (N, 3) sample arrays of the planner). No I/O.
"""

from __future__ import annotations

from typing import Callable

import numpy as np

CACHE_ROWS = 16384  # rows per chunk of a row-wise computation: its temporaries stay in the CPU's cache


def by_chunks(row_wise: Callable[..., np.ndarray | tuple[np.ndarray, ...]], *arrays: np.ndarray,
              rows: int = CACHE_ROWS, margin: int = 0) -> np.ndarray | tuple[np.ndarray, ...]:
    """``row_wise(*arrays)`` computed on consecutive chunks of ``rows`` rows (of every array in
    ``arrays``, all of one length N) and joined: the same numbers where each output row depends
    only on the input rows within ``margin`` of it (a finite difference's neighbours), at a
    fraction of the time on large arrays (numpy's temporaries of a few hundred thousand rows
    miss the cache and fault in fresh pages: 2-10x slower a row). ``row_wise`` returns one
    array or a tuple of arrays, each of N rows."""
    n = len(arrays[0])
    if n <= rows:
        return row_wise(*arrays)
    outs: list[np.ndarray] = []
    single = False
    for a in range(0, n, rows):
        b = min(a + rows, n)
        lo, hi = max(a - margin, 0), min(b + margin, n)
        part = row_wise(*(x[lo:hi] for x in arrays))
        single = not isinstance(part, tuple)
        parts = (part,) if single else part
        if not outs:
            outs = [np.empty((n,) + p.shape[1:], dtype=p.dtype) for p in parts]
        for out, p in zip(outs, parts):
            out[a:b] = p[a - lo:b - lo]
    return outs[0] if single else tuple(outs)


def cross_rows(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product a x b of (..., 3) arrays (either may be one (3,) vector); the same
    as ``np.cross``."""
    a, b = np.broadcast_arrays(np.asarray(a, dtype=float), np.asarray(b, dtype=float))
    out = np.empty(a.shape)
    out[..., 0] = a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1]
    out[..., 1] = a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2]
    out[..., 2] = a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]
    return out


def row_dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise dot product of (..., 3) arrays (either may be one (3,) vector)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def row_norm(a: np.ndarray) -> np.ndarray:
    """Euclidean length of each (..., 3) row."""
    return np.sqrt(row_dot(a, a))


def unit_rows(a: np.ndarray) -> np.ndarray:
    """Each (..., 3) row divided by its length."""
    return a / row_norm(a)[..., None]


def max_last(a: np.ndarray) -> np.ndarray:
    """Maximum over the (short) last axis."""
    out = a[..., 0].copy()
    for k in range(1, a.shape[-1]):
        np.maximum(out, a[..., k], out=out)
    return out


def _flat_rows(a: np.ndarray) -> np.ndarray:
    """(N, k): each row's trailing axes laid out flat, in C order."""
    return np.ascontiguousarray(a).reshape(len(a), int(np.prod(a.shape[1:], dtype=int)))


def max_rows(a: np.ndarray) -> np.ndarray:
    """Maximum of each row over all its trailing axes: ``a.max(axis=(1, 2, ...))``, which numpy
    runs several times slower on rows of a few elements (up to 8 taken column by column)."""
    flat = _flat_rows(a)
    return max_last(flat) if flat.shape[1] <= 8 else flat.max(axis=1)


def any_rows(a: np.ndarray) -> np.ndarray:
    """Whether any element of each row over its (short) trailing axes is true: ``a.any(axis=(1, ...))``."""
    flat = _flat_rows(a)
    out = flat[:, 0].copy()
    for k in range(1, flat.shape[1]):
        np.logical_or(out, flat[:, k], out=out)
    return out


def sum_rows(a: np.ndarray) -> np.ndarray:
    """Sum of each row over its (short) trailing axes, added in order: the same numbers as
    ``a.sum(axis=(1, ...))`` for rows of under 8 elements (numpy adds those in order too)."""
    flat = _flat_rows(a)
    out = flat[:, 0].copy()
    for k in range(1, flat.shape[1]):
        out += flat[:, k]
    return out


def true_runs(mask: np.ndarray) -> list[tuple[int, int]]:
    """[start, stop) of each run of True in the 1-D ``mask``."""
    edges = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.where(edges == 1)[0].tolist(), np.where(edges == -1)[0].tolist()))

"""The arrays the numba kernels of the laws and their building blocks take, built one way.

A kernel loops over flat (runs·n,) arrays — or, for per-subsystem gains, (k, n) stacks it
indexes modulo n — so a wrapper hands it views of what it was given whenever it can: one
vehicle's (n,) arrays as they are, C-contiguous batches viewed flat, and only a broadcast (a
gain or an input shared by every run) materialised, once.
"""

from __future__ import annotations

import numpy as np

from fcservice.control.subsystems import SubsystemInputs

__all__ = ["flat", "flats", "gain_rows", "input_flats", "output", "stacked_gains"]


def flat(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """x broadcast to `shape`, as the flat C-contiguous float array a kernel loops over: x itself
    for one vehicle (n,), a view of a contiguous batch, a copy only of a broadcast."""
    if x.shape != shape:
        return np.array(np.broadcast_to(x, shape), dtype=float).reshape(-1)
    return x if x.ndim == 1 else np.ascontiguousarray(x).reshape(-1)


def flats(shape: tuple[int, ...], *arrays: np.ndarray) -> list[np.ndarray]:
    """`flat` of each of `arrays`."""
    return [flat(x, shape) for x in arrays]


def input_flats(inputs: SubsystemInputs) -> tuple[np.ndarray, ...]:
    """x1, x2, yd, ẏd, ÿd, F, G as `flat` arrays (``SubsystemInputs`` holds one shape)."""
    arrays = (inputs.x1, inputs.x2, inputs.yd, inputs.yd_dot, inputs.yd_ddot, inputs.f_nominal, inputs.g_nominal)
    if inputs.x1.ndim == 1:
        return arrays
    return tuple(np.ascontiguousarray(x).reshape(-1) for x in arrays)


def stacked_gains(*gains: np.ndarray) -> tuple[np.ndarray, tuple[int, ...]]:
    """Gain arrays (…, n) broadcast together and stacked flat, (k, size) C-contiguous, writeable
    float64 (so the kernels see one type whatever the gains' origin: presets are read-only,
    ``select`` makes copies), with their common shape (…, n)."""
    together = np.broadcast_arrays(*gains)
    return np.stack(together).astype(np.float64, copy=False).reshape(len(gains), -1), together[0].shape


def gain_rows(stacked: tuple[np.ndarray, tuple[int, ...]], shape: tuple[int, ...]) -> np.ndarray:
    """Stacked gains (`stacked_gains`) for inputs shaped `shape` (…, n): as they are when
    per subsystem (n,) or per run (…, n) alike (the kernels tell them apart by size),
    broadcast to `shape` (a copy) otherwise."""
    rows, gains_shape = stacked
    if gains_shape != shape and gains_shape != shape[-1:]:
        count = rows.shape[0]
        rows = np.array(np.broadcast_to(rows.reshape(count, *gains_shape), (count, *shape))).reshape(count, -1)
    return rows


def output(rows: int, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """A new (rows, …) result array and its flat (rows, size) view for a kernel to fill."""
    out = np.empty((rows,) + shape)
    return out, (out if len(shape) == 1 else out.reshape(rows, -1))

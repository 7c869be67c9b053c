"""The one convention for the arrays the numba kernels of the laws and their blocks take.

- Signals are flat: a (runs…, n) array is handed over as (size,) = (runs·n,), element
  k = run·n + subsystem; one vehicle's (n,) arrays as they are, C-contiguous batches as views,
  only a broadcast (an input shared by every run) materialised (`flat`, `input_flats`).
- Per-element memory of width m (network weights) is (size, m).
- Gains are one record array whose field names are the ``Gains`` attributes (`gain_records`):
  (n,) when every run shares them, (size,) when they have batch axes of their own
  (`records_for`). A kernel reads the gains of element k as ``p = gains[k % gains.shape[0]]``,
  then ``p.c_check``: the layout is the list of names, written once, and the kernel reads them
  by name.
- Results go into one (count, size) array a wrapper allocates (`output`), unpacked right after
  the call in the order the kernel's docstring gives.
"""

from __future__ import annotations

import numpy as np

from fcservice.control.subsystems import SubsystemInputs

__all__ = ["flat", "flat_rows", "flats", "gain_records", "input_flats", "output", "records_for"]


def flat(x: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """x broadcast to `shape`, as the flat C-contiguous float array a kernel loops over: x itself
    for one vehicle (n,), a view of a contiguous batch, a copy only of a broadcast."""
    if x.shape != shape:
        return np.array(np.broadcast_to(x, shape), dtype=float).reshape(-1)
    return x if x.ndim == 1 else np.ascontiguousarray(x).reshape(-1)


def flats(shape: tuple[int, ...], *arrays: np.ndarray) -> list[np.ndarray]:
    """`flat` of each of `arrays`."""
    return [flat(x, shape) for x in arrays]


def flat_rows(x: np.ndarray) -> np.ndarray:
    """Per-element memory (…, n, m) as the (size, m) a kernel reads (a view when contiguous)."""
    return x if x.ndim == 2 else np.ascontiguousarray(x).reshape(-1, x.shape[-1])


def input_flats(inputs: SubsystemInputs) -> tuple[np.ndarray, ...]:
    """x1, x2, yd, ẏd, ÿd, F, G as `flat` arrays (``SubsystemInputs`` holds one shape)."""
    arrays = (inputs.x1, inputs.x2, inputs.yd, inputs.yd_dot, inputs.yd_ddot, inputs.f_nominal, inputs.g_nominal)
    if inputs.x1.ndim == 1:
        return arrays
    return tuple(np.ascontiguousarray(x).reshape(-1) for x in arrays)


def gain_records(**gains: np.ndarray | float) -> np.ndarray:
    """Per-subsystem gains (…, n) broadcast together into one C-contiguous record array (…, n)
    whose fields are the keyword names, float64 each: what a kernel reads by name."""
    arrays = np.broadcast_arrays(*(np.asarray(value, dtype=float) for value in gains.values()))
    records = np.empty(arrays[0].shape, dtype=np.dtype([(name, np.float64) for name in gains]))
    for name, array in zip(gains, arrays):
        records[name] = array
    return records


def records_for(records: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`gain_records` for inputs shaped `shape` (…, n): as they are when shared (n,) or already
    per element, else broadcast to `shape` (a copy); always flat."""
    if records.shape == shape[-1:]:
        return records
    if records.shape != shape:
        records = np.array(np.broadcast_to(records, shape))
    return records.reshape(-1)


def output(rows: int, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """A new (rows, …) result array and its flat (rows, size) view for a kernel to fill."""
    out = np.empty((rows,) + shape)
    return out, (out if len(shape) == 1 else out.reshape(rows, -1))

"""The one convention for the arrays the numba kernels of the laws and their blocks take.

- Signals are flat: a (runs…, n) array is handed over as (size,) = (runs·n,), element
  k = run·n + subsystem; one vehicle's (n,) arrays as they are, C-contiguous batches as views,
  only a broadcast (an input shared by every run) materialised (`flat`, `input_flats`).
- Per-element memory of width m (network weights) is (size, m).
- Gains are one float array (n, count) when every run shares them, (size, count) when they have
  batch axes of their own (`gain_stack`, `gains_for`), its last axis laid out by a module's
  `gain_layout` of names: a kernel reads the gains of element k as
  ``p = gains[k % gains.shape[0]]``, then ``p[_GAINS.c_check]``. The names are the one list;
  positions follow from it. (A record array read as ``p.c_check`` would read better, but numba
  types a structured array in Python at every call: tens of µs per control step.)
- Results go into one (count, size) array a wrapper allocates (`output`), unpacked right after
  the call in the order the kernel's docstring gives.
"""

from __future__ import annotations

from collections import namedtuple
from typing import Protocol, cast

import numpy as np

from fcservice.control.subsystems import SubsystemInputs

__all__ = [
    "GainLayout",
    "InputFlats",
    "flat",
    "flat_rows",
    "flats",
    "gain_layout",
    "gain_stack",
    "gains_for",
    "input_bounds",
    "input_flats",
    "output",
]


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


#: x1, x2, yd, ẏd, ÿd, F, G of `SubsystemInputs`, flat.
InputFlats = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def input_flats(inputs: SubsystemInputs) -> InputFlats:
    """x1, x2, yd, ẏd, ÿd, F, G as `flat` arrays (``SubsystemInputs`` holds one shape)."""
    arrays = (inputs.x1, inputs.x2, inputs.yd, inputs.yd_dot, inputs.yd_ddot, inputs.f_nominal, inputs.g_nominal)
    if inputs.x1.ndim == 1:
        return arrays
    x1, x2, yd, yd_dot, yd_ddot, f, g = (np.ascontiguousarray(x).reshape(-1) for x in arrays)
    return x1, x2, yd, yd_dot, yd_ddot, f, g


def input_bounds(inputs: SubsystemInputs) -> tuple[bool, np.ndarray, np.ndarray]:
    """(whether the inputs bound U, their u_lower, u_upper as flat arrays — empty stand-ins of the
    same type otherwise): a limited law's kernel clips to the caller's bounds where given, else
    to its own limit."""
    if inputs.u_lower is None or inputs.u_upper is None:  # both or neither (`SubsystemInputs`)
        return False, _NO_BOUNDS, _NO_BOUNDS
    lower, upper = flats(inputs.shape, inputs.u_lower, inputs.u_upper)
    return True, lower, upper


_NO_BOUNDS = np.empty(0)


class GainLayout(Protocol):
    """What `gain_layout` makes, as the type checker sees it: each name's position, and the names
    (a named tuple at run time, which numba reads as a constant)."""

    _fields: tuple[str, ...]

    def __getattr__(self, name: str) -> int: ...


def gain_layout(*names: str) -> GainLayout:
    """The gains a kernel reads, by name: a named tuple of their positions in `gain_stack`'s last
    axis (``layout.c_check == 1``), a module-level constant the kernels read as
    ``p[_GAINS.c_check]``. The names are written once, here; every index follows from them."""
    return cast(GainLayout, namedtuple("GainLayout", names)(*range(len(names))))


def gain_stack(layout: GainLayout, **gains: np.ndarray | float) -> np.ndarray:
    """Per-subsystem gains (…, n) broadcast together and stacked on a last axis in `layout`'s
    order, (…, n, count) C-contiguous float64; the keywords must be exactly the layout's names."""
    names = layout._fields
    if set(gains) != set(names):
        raise ValueError(f"gains {sorted(gains)} do not match the kernel's layout {sorted(names)}")
    arrays = np.broadcast_arrays(*(np.asarray(gains[name], dtype=float) for name in names))
    return np.ascontiguousarray(np.stack(arrays, axis=-1))


def gains_for(stack: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`gain_stack` for inputs shaped `shape` (…, n): (n, count) as it is when shared, else
    broadcast to `shape` (a copy) and viewed as (size, count)."""
    if stack.shape[:-1] == shape[-1:]:
        return stack
    if stack.shape[:-1] != shape:
        stack = np.array(np.broadcast_to(stack, shape + stack.shape[-1:]))
    return stack.reshape(-1, stack.shape[-1])


def output(rows: int, shape: tuple[int, ...]) -> tuple[np.ndarray, np.ndarray]:
    """A new (rows, …) result array and its flat (rows, size) view for a kernel to fill."""
    out = np.empty((rows,) + shape)
    return out, (out if len(shape) == 1 else out.reshape(rows, -1))

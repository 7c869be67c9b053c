"""Chebyshev polynomial terms for the fuzzy-Chebyshev network (III.57-III.58, corrected).

    T_0 = 1,  T_1 = x,  T_{l+1}(x) = 2 x T_l(x) - T_{l-1}(x)

on x = clip(chi / scale, -1, 1): the polynomials are bounded by 1 only on [-1, 1], so the
input is scaled there (scale a parameter) and clipped, which keeps the regressor bounded.
`chebyshev_row` is the scalar numba core, callable from the laws' kernels.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fcservice.control.kernel_arrays import flat

__all__ = ["ChebyshevParameterError", "chebyshev_terms", "chebyshev_row"]


class ChebyshevParameterError(ValueError):
    """A Chebyshev order or input scale that cannot be used."""


def chebyshev_terms(chi: np.ndarray, order: int, scale: float | np.ndarray = 1.0) -> np.ndarray:
    """T_0..T_order of clip(chi/scale, -1, 1), shaped (..., order + 1) for chi (...) (III.58).

    `scale` broadcasts against chi (e.g. one scale per subsystem on chi's last axis).
    """
    if isinstance(order, bool) or not isinstance(order, (int, np.integer)) or order < 0:
        raise ChebyshevParameterError(f"order must be an integer >= 0, got {order!r}")
    scale = np.asarray(scale, dtype=float)
    if not (np.all(np.isfinite(scale)) and np.all(scale > 0.0)):
        raise ChebyshevParameterError(f"scale must be finite and > 0, got {scale!r}")
    chi = np.asarray(chi, dtype=float)
    shape = np.broadcast_shapes(chi.shape, scale.shape)
    out = np.empty(shape + (order + 1,))
    _terms_kernel(flat(chi, shape), flat(scale, shape), out.reshape(-1, order + 1))
    return out


@njit(cache=True)
def chebyshev_row(chi: float, scale: float, out: np.ndarray) -> None:
    """T_0..T_L of clip(chi/scale, -1, 1) into out (L + 1,), for one input (III.58)."""
    x = chi / scale
    # not min/max: a NaN input stays NaN
    if x < -1.0:
        x = -1.0
    elif x > 1.0:
        x = 1.0
    previous, current = 1.0, x
    out[0] = previous
    if out.shape[0] > 1:
        out[1] = current
    for order in range(2, out.shape[0]):
        previous, current = current, 2.0 * x * current - previous
        out[order] = current


@njit(cache=True)
def _terms_kernel(chi: np.ndarray, scale: np.ndarray, out: np.ndarray) -> None:
    for r in range(chi.shape[0]):
        chebyshev_row(chi[r], scale[r], out[r])

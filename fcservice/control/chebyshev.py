"""Chebyshev polynomial terms for the fuzzy-Chebyshev network (III.57-III.58, corrected).

    T_0 = 1,  T_1 = x,  T_{l+1}(x) = 2 x T_l(x) - T_{l-1}(x)

on x = clip(chi / scale, -1, 1): the polynomials are bounded by 1 only on [-1, 1], so the
input is scaled there (scale a parameter) and clipped, which keeps the regressor bounded.
"""

from __future__ import annotations

import numpy as np

__all__ = ["ChebyshevParameterError", "chebyshev_terms"]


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
    x = np.minimum(np.maximum(np.asarray(chi, dtype=float) / scale, -1.0), 1.0)  # np.clip, cheaper
    terms = [np.ones_like(x), x]
    for _ in range(1, order):
        terms.append(2.0 * x * terms[-1] - terms[-2])
    return np.stack(terms[: order + 1], axis=-1)

"""Gaussian radial basis function layer (IV.6, IV.14-IV.15; III.24).

    H_j(chi) = exp( -|| chi/s - c_j ||^2 / (2 b^2) ),   j = 1..m

with centres c_j (m, d), width b and an input scale s (chi is divided by s element-wise, so
signals of any magnitude can be mapped onto the centres' span).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from numba import njit

__all__ = ["RbfLayer", "RbfParameterError", "rbf_basis"]

# exp(x) == 0.0 exactly for every double x below this
_EXP_UNDERFLOW = -746.0


class RbfParameterError(ValueError):
    """RBF centres, width or input scale that do not define a network."""


@dataclass(frozen=True, eq=False)
class RbfLayer:
    """Centres (m, d), a width b > 0 and an input scale broadcastable to (..., d).

    The default is the (2, 5, 1) network of IV.6: c_j = (c, c) for c in linspace(-3, 3, 5),
    b = 1, no scaling.
    """

    centres: np.ndarray = field(default_factory=lambda: _diagonal_centres(2, 5, 3.0))
    width: float = 1.0
    input_scale: np.ndarray | float = 1.0

    def __post_init__(self) -> None:
        # an owned C-contiguous float copy: the one array layout the kernels are compiled for
        centres = np.array(self.centres, dtype=float, order="C")
        scale = np.asarray(self.input_scale, dtype=float)
        if centres.ndim != 2 or centres.shape[0] == 0 or centres.shape[1] == 0:
            raise RbfParameterError(f"centres must be shaped (nodes, inputs), got {centres.shape}")
        if not np.all(np.isfinite(centres)):
            raise RbfParameterError("centres must be finite")
        if not (np.isfinite(self.width) and self.width > 0.0):
            raise RbfParameterError(f"width must be a finite number > 0, got {self.width!r}")
        if not (np.all(np.isfinite(scale)) and np.all(scale > 0.0)):
            raise RbfParameterError(f"input_scale must be finite and > 0, got {self.input_scale!r}")
        if scale.ndim > 0 and scale.shape[-1] not in (1, centres.shape[1]):
            raise RbfParameterError(
                f"input_scale's last axis ({scale.shape[-1]}) must be 1 or the input size {centres.shape[1]}"
            )
        object.__setattr__(self, "centres", centres)
        object.__setattr__(self, "input_scale", scale)

    @classmethod
    def on_diagonal(
        cls,
        inputs: int = 2,
        nodes: int = 5,
        span: float = 3.0,
        width: float = 1.0,
        input_scale: np.ndarray | float = 1.0,
    ) -> RbfLayer:
        """Centres c*(1, ..., 1) for c in linspace(-span, span, nodes).

        `on_diagonal()` is IV.6's (2, 5, 1) network; `on_diagonal(5, width=0.03)` is III.24's.
        """
        return cls(_diagonal_centres(inputs, nodes, span), width, input_scale)

    @cached_property
    def unit_scale(self) -> bool:
        """Whether the input scale is 1 everywhere (then chi is used as it is)."""
        return bool(np.all(self.input_scale == 1.0))

    @property
    def nodes(self) -> int:
        """Number of hidden nodes m."""
        return int(self.centres.shape[0])

    @property
    def inputs(self) -> int:
        """Input size d."""
        return int(self.centres.shape[1])


def _diagonal_centres(inputs: int, nodes: int, span: float) -> np.ndarray:
    levels = np.linspace(-span, span, nodes)
    return np.repeat(levels[:, None], inputs, axis=1)


def rbf_basis(layer: RbfLayer, chi: np.ndarray) -> np.ndarray:
    """The hidden-layer outputs H(chi) (..., m) for inputs chi (..., d) (IV.15 / III.24)."""
    chi = np.asarray(chi, dtype=float)
    if chi.shape[-1:] != (layer.inputs,):
        raise RbfParameterError(f"this RBF layer takes inputs shaped (..., {layer.inputs}), got {chi.shape}")
    scaled = chi if layer.unit_scale else chi / layer.input_scale
    rows = np.ascontiguousarray(scaled).reshape(-1, layer.inputs)
    if not rows.flags.writeable:
        rows = rows.copy()
    out = np.empty(scaled.shape[:-1] + (layer.nodes,))
    _basis_rows(rows, layer.centres, float(layer.width), out.reshape(-1, layer.nodes))
    return out


@njit(cache=True)
def _basis_rows(chi: np.ndarray, centres: np.ndarray, width: float, out: np.ndarray) -> None:
    for r in range(chi.shape[0]):
        gaussians_into(chi[r], centres, width, out[r])


@njit(cache=True, inline="always")
def gaussians_into(chi: np.ndarray, centres: np.ndarray, width: float, h: np.ndarray) -> None:
    """H_j(chi) (IV.15) written into h (m,) for one input chi (d,) already divided by its scale.

    The scalar core of `rbf_basis`, for kernels of the laws that evaluate a network per run and
    subsystem without temporaries.
    """
    denominator = -2.0 * width**2
    for j in range(centres.shape[0]):
        distance2 = 0.0
        for i in range(centres.shape[1]):
            offset = chi[i] - centres[j, i]
            distance2 += offset * offset
        exponent = distance2 / denominator
        # exp underflows to exactly 0 below −745.13: skip it there (narrow widths, far inputs)
        h[j] = 0.0 if exponent < _EXP_UNDERFLOW else math.exp(exponent)


@njit(cache=True, inline="always")
def network_output(weights: np.ndarray, h: np.ndarray) -> float:
    """π̂ᵀH, the linear output layer of a network on its basis H (IV.18–IV.19, III.54)."""
    total = 0.0
    for j in range(h.shape[0]):
        total += weights[j] * h[j]
    return total

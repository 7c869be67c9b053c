"""Fuzzy membership functions and the normalised product-inference basis (III.2.4, III.3.3,
III.23, III.56).

A set of membership functions on one input is Gaussians exp(-((chi - c)/sigma)^2 / 2),
optionally flanked by two sigmoid shoulders (III.2.4). The basis over x1 x x2 is

    Phi_jk = mu_j(x1) mu_k(x2) / sum_{j,k} mu_j(x1) mu_k(x2)        (III.23, III.56)

computed from log-memberships (a softmax), so it stays exact and sums to 1 even where every
membership underflows, as it does far from the centres with the thesis's narrow widths (0.034).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from scipy.special import log_expit

__all__ = [
    "FuzzyParameterError",
    "MembershipFunctions",
    "log_membership",
    "membership",
    "product_basis",
]


_FAR = 1e6


class FuzzyParameterError(ValueError):
    """Membership-function parameters that do not define fuzzy sets."""


@dataclass(frozen=True, eq=False)
class MembershipFunctions:
    """Gaussian fuzzy sets (centres, std) with optional sigmoid shoulders.

    With `shoulders = (left, right)`, the set is [left sigmoid, Gaussians..., right sigmoid]:
    1/(1 + exp(slope (chi - left))) and 1/(1 + exp(-slope (chi - right))).
    """

    centres: np.ndarray
    std: float
    shoulders: tuple[float, float] | None = None
    shoulder_slope: float = 0.0

    def __post_init__(self) -> None:
        centres = np.atleast_1d(np.asarray(self.centres, dtype=float))
        if centres.ndim != 1 or not np.all(np.isfinite(centres)):
            raise FuzzyParameterError(f"centres must be a finite 1-D array, got {self.centres!r}")
        if not (math.isfinite(self.std) and self.std > 0.0):
            raise FuzzyParameterError(f"std must be a finite number > 0, got {self.std!r}")
        if self.shoulders is not None:
            left, right = self.shoulders
            if not (math.isfinite(left) and math.isfinite(right) and left < right):
                raise FuzzyParameterError(
                    f"shoulders must be finite with left < right, got {self.shoulders!r}"
                )
            if not (math.isfinite(self.shoulder_slope) and self.shoulder_slope > 0.0):
                raise FuzzyParameterError(f"shoulder_slope must be > 0, got {self.shoulder_slope!r}")
        object.__setattr__(self, "centres", centres)

    @classmethod
    def thesis(cls) -> MembershipFunctions:
        """The five sets of III.2.4 (AFNN-DBC):

            mu1 = 1/(1 + exp((3pi/2)(chi + 2pi/3)))      mu5 = 1/(1 + exp(-(3pi/2)(chi - 2pi/3)))
            mu2,3,4 = exp(-((chi - c)/(pi/3))^2),  c = -pi/6, 0, pi/6
        """
        return cls(
            centres=np.array([-math.pi / 6, 0.0, math.pi / 6]),
            std=(math.pi / 3) / math.sqrt(2.0),  # exp(-(d/w)^2) = exp(-(d/(w/sqrt2))^2 / 2)
            shoulders=(-2 * math.pi / 3, 2 * math.pi / 3),
            shoulder_slope=3 * math.pi / 2,
        )

    @classmethod
    def gaussian(
        cls, centres: np.ndarray | None = None, std: float = 0.034
    ) -> MembershipFunctions:
        """Gaussian sets exp(-((chi - c)/std)^2 / 2) (III.3.3, AFCN-CSOSMC); the default is the
        thesis's five centres linspace(-3, 3, 5) with std 0.034."""
        return cls(np.linspace(-3.0, 3.0, 5) if centres is None else centres, std)

    @cached_property
    def reach(self) -> tuple[float, float]:
        """The range chi is clipped to: 1e6 std beyond the outermost centres."""
        return float(self.centres.min()) - _FAR * self.std, float(self.centres.max()) + _FAR * self.std

    @property
    def size(self) -> int:
        """Number of fuzzy sets."""
        return self.centres.size + (2 if self.shoulders is not None else 0)


def log_membership(sets: MembershipFunctions, chi: np.ndarray) -> np.ndarray:
    """log mu_j(chi), shaped (..., size) for chi (...); finite for finite chi.

    chi is first clipped to 1e6 std beyond the outermost centre, where every Gaussian degree
    has long underflowed: this keeps which set is nearest and avoids overflow in the square.
    """
    low, high = sets.reach
    chi = np.minimum(np.maximum(np.asarray(chi, dtype=float), low), high)  # np.clip, cheaper on a few elements
    gaussians = -0.5 * ((chi[..., None] - sets.centres) / sets.std) ** 2
    if sets.shoulders is None:
        return gaussians
    left, right = sets.shoulders
    slope = sets.shoulder_slope
    # written into one array: np.concatenate costs more than the three parts on a few inputs
    log_mu = np.empty(chi.shape + (sets.size,))
    log_mu[..., 0] = log_expit(-slope * (chi - left))
    log_mu[..., 1:-1] = gaussians
    log_mu[..., -1] = log_expit(slope * (chi - right))
    return log_mu


def membership(sets: MembershipFunctions, chi: np.ndarray) -> np.ndarray:
    """Membership degrees mu_j(chi) in [0, 1], shaped (..., size) for chi (...)."""
    return np.exp(log_membership(sets, chi))


def product_basis(
    sets_1: MembershipFunctions, x1: np.ndarray, sets_2: MembershipFunctions, x2: np.ndarray
) -> np.ndarray:
    """Normalised product-inference basis over x1 x x2 (III.23, III.56), (..., m1*m2).

    Rule j*m2 + k fires with mu_j(x1) mu_k(x2); the outputs are >= 0 and sum to 1.
    """
    log_1 = log_membership(sets_1, x1)
    log_2 = log_membership(sets_2, x2)
    log_rules = log_1[..., :, None] + log_2[..., None, :]
    weights = log_rules.reshape(*log_rules.shape[:-2], -1)
    # the softmax, written out and in place: scipy.special.softmax's dispatch costs more than
    # the sums here
    weights -= weights.max(axis=-1, keepdims=True)
    np.exp(weights, out=weights)
    weights /= weights.sum(axis=-1, keepdims=True)
    return weights

"""Fuzzy membership functions and the normalised product-inference basis (III.2.4, III.3.3,
III.23, III.56).

A set of membership functions on one input is Gaussians exp(-((chi - c)/sigma)^2 / 2),
optionally flanked by two sigmoid shoulders (III.2.4). The basis over x1 x x2 is

    Phi_jk = mu_j(x1) mu_k(x2) / sum_{j,k} mu_j(x1) mu_k(x2)        (III.23, III.56)

computed from log-memberships (a softmax), so it stays exact and sums to 1 even where every
membership underflows, as it does far from the centres with the thesis's narrow widths (0.034).

The numeric work is in numba kernels. Their scalar cores are callable from the laws' own
kernels, one input at a time and without temporaries: `log_membership_row` and
`normalised_norm2` (on the sets' `MembershipFunctions.kernel_args`), `product_basis_row`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
from numba import njit

from fcservice.control.kernel_arrays import flat

__all__ = [
    "FuzzyParameterError",
    "MembershipFunctions",
    "log_membership",
    "membership",
    "product_basis",
    "log_membership_row",
    "product_basis_row",
    "normalised_norm2",
]


_FAR = 1e6


class FuzzyParameterError(ValueError):
    """Membership-function parameters that do not define fuzzy sets."""


#: `MembershipFunctions` as the kernel cores take them (`MembershipFunctions.kernel_args`).
MembershipArgs = tuple[np.ndarray, float, bool, float, float, float, float, float]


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
                raise FuzzyParameterError(f"shoulders must be finite with left < right, got {self.shoulders!r}")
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
    def gaussian(cls, centres: np.ndarray | None = None, std: float = 0.034) -> MembershipFunctions:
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

    @cached_property
    def kernel_args(self) -> MembershipArgs:
        """The sets as the kernel cores take them (`log_membership_row`, `normalised_norm2`):
        (centres (m,), std, has shoulders, left, right, shoulder slope, low, high), with
        low, high = `reach`."""
        left, right = self.shoulders if self.shoulders is not None else (0.0, 0.0)
        low, high = self.reach
        centres = np.array(self.centres, dtype=float, order="C")
        return (
            centres,
            float(self.std),
            self.shoulders is not None,
            float(left),
            float(right),
            float(self.shoulder_slope),
            low,
            high,
        )


def log_membership(sets: MembershipFunctions, chi: np.ndarray) -> np.ndarray:
    """log mu_j(chi), shaped (..., size) for chi (...); finite for finite chi.

    chi is first clipped to 1e6 std beyond the outermost centre, where every Gaussian degree
    has long underflowed: this keeps which set is nearest and avoids overflow in the square.
    """
    chi = np.asarray(chi, dtype=float)
    out = np.empty(chi.shape + (sets.size,))
    _log_membership_kernel(*sets.kernel_args, flat(chi, chi.shape), out.reshape(-1, sets.size))
    return out


def membership(sets: MembershipFunctions, chi: np.ndarray) -> np.ndarray:
    """Membership degrees mu_j(chi) in [0, 1], shaped (..., size) for chi (...)."""
    degrees: np.ndarray = np.exp(log_membership(sets, chi))
    return degrees


def product_basis(
    sets_1: MembershipFunctions, x1: np.ndarray, sets_2: MembershipFunctions, x2: np.ndarray
) -> np.ndarray:
    """Normalised product-inference basis over x1 x x2 (III.23, III.56), (..., m1*m2).

    Rule j*m2 + k fires with mu_j(x1) mu_k(x2); the outputs are >= 0 and sum to 1.
    """
    x1 = np.asarray(x1, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    shape = np.broadcast_shapes(x1.shape, x2.shape)
    rules = sets_1.size * sets_2.size
    out = np.empty(shape + (rules,))
    _product_basis_kernel(
        *sets_1.kernel_args, *sets_2.kernel_args, flat(x1, shape), flat(x2, shape), out.reshape(-1, rules)
    )
    return out


@njit(cache=True)
def _clipped(chi: float, low: float, high: float) -> float:
    # not min/max: a NaN input stays NaN
    if chi < low:
        return low
    if chi > high:
        return high
    return chi


@njit(cache=True)
def _log_expit(x: float) -> float:
    """log(1/(1 + exp(-x))) without overflow (scipy.special.log_expit's formula)."""
    if x < 0.0:
        return x - math.log1p(math.exp(x))
    return -math.log1p(math.exp(-x))


@njit(cache=True)
def log_membership_row(
    centres: np.ndarray,
    std: float,
    shoulders: bool,
    left: float,
    right: float,
    slope: float,
    low: float,
    high: float,
    chi: float,
    out: np.ndarray,
) -> None:
    """log mu_j(chi) of one input into out (size,); the parameters are
    `MembershipFunctions.kernel_args`, chi is clipped to [low, high] as in `log_membership`."""
    chi = _clipped(chi, low, high)
    first = 1 if shoulders else 0
    for j in range(centres.shape[0]):
        z = (chi - centres[j]) / std
        out[first + j] = -0.5 * (z * z)
    if shoulders:
        out[0] = _log_expit(-slope * (chi - left))
        out[first + centres.shape[0]] = _log_expit(slope * (chi - right))


@njit(cache=True)
def product_basis_row(log_1: np.ndarray, log_2: np.ndarray, out: np.ndarray) -> None:
    """The normalised product basis (III.23, III.56) of one input pair into out (m1*m2,), from
    the log-memberships of x1 (m1,) and of x2 (m2,) (`log_membership_row`)."""
    m1, m2 = log_1.shape[0], log_2.shape[0]
    # The rules factor, mu_j(x1) mu_k(x2): each input's degrees are exponentiated once, relative
    # to its largest (so each sum is >= 1, exact where every degree underflows), then multiplied
    # and normalised with one division. x2's degrees wait in out's first row, which is written
    # last (j = 0), in place.
    top_1, top_2 = _max(log_1), _max(log_2)
    total_2 = 0.0
    for k in range(m2):
        degree = math.exp(log_2[k] - top_2)
        out[k] = degree
        total_2 += degree
    total_1 = 0.0
    for j in range(m1 - 1, -1, -1):
        degree = math.exp(log_1[j] - top_1)
        total_1 += degree
        for k in range(m2):
            out[j * m2 + k] = degree * out[k]
    scale = 1.0 / (total_1 * total_2)
    for rule in range(m1 * m2):
        out[rule] *= scale


@njit(cache=True)
def normalised_norm2(
    centres: np.ndarray,
    std: float,
    shoulders: bool,
    left: float,
    right: float,
    slope: float,
    low: float,
    high: float,
    chi: float,
) -> float:
    """sum_j (mu_j(chi) / sum_k mu_k(chi))^2 of one input; the parameters are
    `MembershipFunctions.kernel_args`.

    The product basis factors, Phi_jk = mu_j(x1) mu_k(x2) / (sum mu(x1) sum mu(x2)), so its
    sum of squares (III.23) is normalised_norm2(x1) normalised_norm2(x2), without forming it.
    Degrees are taken relative to exp(top), top the largest log-degree (up to log 2 for the
    shoulders, whose log-degree min(y, 0) - log1p(exp(-|y|)) is within log 2 of min(y, 0)),
    so that, as in `product_basis`, it is exact where every degree underflows; and it needs
    no logarithm.
    """
    chi = _clipped(chi, low, high)
    # the largest Gaussian log-degree is the nearest centre's
    nearest = abs(chi - centres[0])
    for j in range(1, centres.shape[0]):
        nearest = min(nearest, abs(chi - centres[j]))
    z = nearest / std
    top = -0.5 * (z * z)
    y_left = -slope * (chi - left)
    y_right = slope * (chi - right)
    if shoulders:
        top = max(top, min(y_left, 0.0), min(y_right, 0.0))
    total = 0.0
    squares = 0.0
    for j in range(centres.shape[0]):
        z = (chi - centres[j]) / std
        degree = math.exp(-0.5 * (z * z) - top)
        total += degree
        squares += degree * degree
    if shoulders:
        for y in (y_left, y_right):
            # expit(y) exp(-top) = exp(min(y, 0) - top) / (1 + exp(-|y|)), without overflow
            degree = math.exp(min(y, 0.0) - top) / (1.0 + math.exp(-abs(y)))
            total += degree
            squares += degree * degree
    return squares / (total * total)


@njit(cache=True)
def _max(values: np.ndarray) -> float:
    top: float = values[0]
    for j in range(1, values.shape[0]):
        top = max(top, values[j])
    return top


@njit(cache=True)
def _log_membership_kernel(
    centres: np.ndarray,
    std: float,
    shoulders: bool,
    left: float,
    right: float,
    slope: float,
    low: float,
    high: float,
    chi: np.ndarray,
    out: np.ndarray,
) -> None:
    for r in range(chi.shape[0]):
        log_membership_row(centres, std, shoulders, left, right, slope, low, high, chi[r], out[r])


@njit(cache=True)
def _product_basis_kernel(
    centres_1: np.ndarray,
    std_1: float,
    shoulders_1: bool,
    left_1: float,
    right_1: float,
    slope_1: float,
    low_1: float,
    high_1: float,
    centres_2: np.ndarray,
    std_2: float,
    shoulders_2: bool,
    left_2: float,
    right_2: float,
    slope_2: float,
    low_2: float,
    high_2: float,
    x1: np.ndarray,
    x2: np.ndarray,
    out: np.ndarray,
) -> None:
    log_1 = np.empty(centres_1.shape[0] + (2 if shoulders_1 else 0))
    log_2 = np.empty(centres_2.shape[0] + (2 if shoulders_2 else 0))
    for r in range(x1.shape[0]):
        log_membership_row(centres_1, std_1, shoulders_1, left_1, right_1, slope_1, low_1, high_1, x1[r], log_1)
        log_membership_row(centres_2, std_2, shoulders_2, left_2, right_2, slope_2, low_2, high_2, x2[r], log_2)
        product_basis_row(log_1, log_2, out[r])

"""Time signals as data: the references of a scenario and its disturbances p_i(t).

A `Signal` is a sum of `Term`s, each active on a window [t_from, t_to). Values and their first
two derivatives are analytic (the thesis's references are smooth between their jumps, and the
controllers need ẏ_d and ÿ_d without numeric differencing). A window edge or a square wave's
edge is a jump in the value and adds no impulse to the derivatives.

Scenario files (TOML) give a signal as a list of tables, e.g.
``x = [{kind = "cos", amplitude = 1.0, period = 40.0, t_from = 10.0, t_to = 60.0}]``;
``omega`` [rad/s], ``period`` [s] or ``frequency`` [Hz] name the rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Mapping, Sequence

import numpy as np
from numba import njit
from numpy.typing import ArrayLike, NDArray

KINDS = ("constant", "ramp", "sin", "cos", "square", "sine_product")
_FIELDS = {
    "constant": {"value"},
    "ramp": {"value", "slope"},
    "sin": {"amplitude", "omega", "phase"},
    "cos": {"amplitude", "omega", "phase"},
    "square": {"amplitude", "omega", "phase"},
    "sine_product": {"amplitude", "omegas"},
}
_WINDOW = {"t_from", "t_to"}
_RATE_ALIASES = {"omega", "period", "frequency"}
_ROW_WIDTH = 10  # kind, value, slope, amplitude, omega, phase, t_from, t_to, first ω, number of ω
_CONSTANT, _RAMP, _SIN, _COS, _SQUARE, _SINE_PRODUCT = range(len(KINDS))


class SignalError(ValueError):
    """A signal definition that cannot be evaluated."""


@dataclass(frozen=True)
class Term:
    """One additive piece of a signal; see the module docstring for the kinds."""

    kind: str
    value: float = 0.0
    slope: float = 0.0
    amplitude: float = 0.0
    omega: float = 0.0
    phase: float = 0.0
    omegas: tuple[float, ...] = ()
    t_from: float = -math.inf
    t_to: float = math.inf

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise SignalError(f"unknown signal kind {self.kind!r}; expected one of {', '.join(KINDS)}")
        numbers = (self.value, self.slope, self.amplitude, self.omega, self.phase, *self.omegas)
        if not all(math.isfinite(x) for x in numbers):
            raise SignalError(f"{self.kind} term has a non-finite parameter")
        if self.kind == "square" and self.omega <= 0.0:
            raise SignalError("a square wave needs a positive rate (omega, period or frequency)")
        if self.kind == "sine_product" and not self.omegas:
            raise SignalError("sine_product needs a non-empty list 'omegas'")
        if not self.t_from < self.t_to:
            raise SignalError(f"empty window: t_from={self.t_from} is not before t_to={self.t_to}")

    @classmethod
    def from_mapping(cls, table: Mapping[str, Any]) -> "Term":
        """A term from its TOML table; unknown keys are an error, never ignored."""
        table = dict(table)
        kind = table.pop("kind", None)
        if kind is None:
            raise SignalError(f"signal term {table} has no 'kind'")
        allowed = set(_FIELDS.get(kind, ())) | _WINDOW
        if "omega" in allowed:
            allowed |= _RATE_ALIASES
        unknown = set(table) - allowed
        if unknown:
            raise SignalError(
                f"{kind} term: unknown key(s) {', '.join(sorted(unknown))}; "
                f"allowed: {', '.join(sorted(allowed))}"
            )
        rates = _RATE_ALIASES & set(table)
        if len(rates) > 1:
            raise SignalError(f"{kind} term: give only one of omega, period, frequency")
        if "period" in table:
            period = float(table.pop("period"))
            if period <= 0:
                raise SignalError(f"{kind} term: period must be positive, got {period}")
            table["omega"] = 2.0 * math.pi / period
        if "frequency" in table:
            table["omega"] = 2.0 * math.pi * float(table.pop("frequency"))
        if "omegas" in table:
            table["omegas"] = tuple(float(w) for w in table["omegas"])
        try:
            return cls(kind=kind, **{k: (v if k == "omegas" else float(v)) for k, v in table.items()})
        except (TypeError, ValueError) as exc:
            if isinstance(exc, SignalError):
                raise
            raise SignalError(f"{kind} term: {exc}") from None


@dataclass(frozen=True)
class Signal:
    """A sum of terms; an empty signal is zero everywhere."""

    terms: tuple[Term, ...] = field(default_factory=tuple)
    #: The terms as rows for `_evaluate_terms` (kind code, parameters, window) and their ω list.
    _rows: NDArray[np.float64] = field(init=False, repr=False, compare=False)
    _omegas: NDArray[np.float64] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        rows, omegas = np.zeros((len(self.terms), _ROW_WIDTH)), []
        for row, term in zip(rows, self.terms):
            row[:] = (KINDS.index(term.kind), term.value, term.slope, term.amplitude, term.omega, term.phase,
                      term.t_from, term.t_to, len(omegas), len(term.omegas))
            omegas.extend(term.omegas)
        object.__setattr__(self, "_rows", rows)
        object.__setattr__(self, "_omegas", np.array(omegas, dtype=float))

    def evaluate(self, t: ArrayLike) -> tuple[Any, Any, Any]:
        """(y, ẏ, ÿ) at time(s) t: floats for a scalar t, arrays for an array."""
        t_arr = np.asarray(t, dtype=float)
        out = np.empty((3, t_arr.size))
        _evaluate_terms(self._rows, self._omegas, np.ascontiguousarray(t_arr.reshape(-1)), out)
        if t_arr.ndim == 0:
            return float(out[0, 0]), float(out[1, 0]), float(out[2, 0])
        return out[0].reshape(t_arr.shape), out[1].reshape(t_arr.shape), out[2].reshape(t_arr.shape)

    def __call__(self, t: ArrayLike) -> Any:
        return self.evaluate(t)[0]

    @classmethod
    def constant(cls, value: float) -> "Signal":
        return cls((Term("constant", value=value),))

    @classmethod
    def from_toml(cls, spec: Sequence[Mapping[str, Any]] | Mapping[str, Any] | float) -> "Signal":
        """A signal from a TOML value: a number (constant), one table, or a list of tables."""
        if isinstance(spec, (int, float)) and not isinstance(spec, bool):
            return cls.constant(float(spec))
        if isinstance(spec, Mapping):
            spec = [spec]
        if not isinstance(spec, Sequence):
            raise SignalError(f"a signal is a number, a table or a list of tables, not {spec!r}")
        return cls(tuple(Term.from_mapping(item) for item in spec))


@njit(cache=True)
def _evaluate_terms(rows: NDArray[np.float64], omegas: NDArray[np.float64], t: NDArray[np.float64],
                    out: NDArray[np.float64]) -> None:
    """out[:, k] = (y, ẏ, ÿ) at t[k]: the sum of the terms active there (zero outside a term's
    window [t_from, t_to))."""
    for k in range(t.size):
        tk = t[k]
        total_y = total_dy = total_ddy = 0.0
        for row in rows:
            kind, value, slope, a, w, phase, t_from, t_to = row[0], row[1], row[2], row[3], row[4], row[5], row[6], row[7]
            if not (tk >= t_from and tk < t_to):
                continue
            y = dy = ddy = 0.0
            if kind == _CONSTANT:
                y = value
            elif kind == _RAMP:
                y, dy = value + slope * tk, slope
            elif kind == _SIN or kind == _COS:
                s, c = math.sin(w * tk + phase), math.cos(w * tk + phase)
                if kind == _SIN:
                    y, dy, ddy = a * s, a * w * c, -a * w * w * s
                else:
                    y, dy, ddy = a * c, -a * w * s, -a * w * w * c
            elif kind == _SQUARE:
                y = a * (1.0 if math.sin(w * tk + phase) >= 0.0 else -1.0)
            else:  # sine_product: a·Π sin(ω_k t), derivatives by the product rule
                y = a
                first = int(row[8])
                for j in range(first, first + int(row[9])):
                    wj = omegas[j]
                    s, c = math.sin(wj * tk), math.cos(wj * tk)
                    # (f·s)' = f'·s + f·w·c ;  (f·s)'' = f''·s + 2 f'·w·c − f·w²·s
                    y, dy, ddy = y * s, dy * s + y * wj * c, ddy * s + 2 * dy * wj * c - y * wj * wj * s
            total_y += y
            total_dy += dy
            total_ddy += ddy
        out[0, k], out[1, k], out[2, k] = total_y, total_dy, total_ddy

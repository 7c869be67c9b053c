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

    def evaluate(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        """(y, ẏ, ÿ) of this term at times t, zero outside its window."""
        if self.kind == "constant":
            y, dy, ddy = np.full_like(t, self.value), np.zeros_like(t), np.zeros_like(t)
        elif self.kind == "ramp":
            y, dy, ddy = self.value + self.slope * t, np.full_like(t, self.slope), np.zeros_like(t)
        elif self.kind in ("sin", "cos"):
            arg = self.omega * t + self.phase
            s, c = np.sin(arg), np.cos(arg)
            a, w = self.amplitude, self.omega
            if self.kind == "sin":
                y, dy, ddy = a * s, a * w * c, -a * w * w * s
            else:
                y, dy, ddy = a * c, -a * w * s, -a * w * w * c
        elif self.kind == "square":
            y = self.amplitude * np.where(np.sin(self.omega * t + self.phase) >= 0.0, 1.0, -1.0)
            dy, ddy = np.zeros_like(t), np.zeros_like(t)
        else:  # sine_product: a·Π sin(ω_k t), derivatives by the product rule
            y, dy, ddy = self._sine_product(t)
        active = (t >= self.t_from) & (t < self.t_to)
        return tuple(np.where(active, part, 0.0) for part in (y, dy, ddy))

    def _sine_product(self, t: NDArray[np.float64]) -> tuple[NDArray[np.float64], ...]:
        y = np.full_like(t, self.amplitude)
        dy = np.zeros_like(t)
        ddy = np.zeros_like(t)
        for w in self.omegas:
            s, c = np.sin(w * t), np.cos(w * t)
            # (f·s)' = f'·s + f·w·c ;  (f·s)'' = f''·s + 2 f'·w·c − f·w²·s
            y, dy, ddy = y * s, dy * s + y * w * c, ddy * s + 2 * dy * w * c - y * w * w * s
        return y, dy, ddy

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

    def evaluate(self, t: ArrayLike) -> tuple[Any, Any, Any]:
        """(y, ẏ, ÿ) at time(s) t: floats for a scalar t, arrays for an array."""
        t_arr = np.asarray(t, dtype=float)
        total = [np.zeros_like(t_arr) for _ in range(3)]
        for term in self.terms:
            for acc, part in zip(total, term.evaluate(t_arr)):
                acc += part
        if t_arr.ndim == 0:
            return float(total[0]), float(total[1]), float(total[2])
        return total[0], total[1], total[2]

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

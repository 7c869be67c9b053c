"""The six SISO subsystems of the thesis model (II.25-II.27) as the laws see them.

Subsystem order is always `AXES`; arrays of subsystem quantities are shaped (..., n) with the
subsystems on the last axis, so one code path serves the attitude rig (n = 3), free flight
(n = 6) and batches of independent runs (leading axes).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, fields
from typing import Union

import numpy as np

from fcservice.control.vehicle import NominalVehicle

__all__ = [
    "AXES",
    "POSITION",
    "ATTITUDE",
    "SubsystemShapeError",
    "SubsystemInputs",
    "axis_indices",
    "nominal_model",
]

AXES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
POSITION = slice(0, 3)
ATTITUDE = slice(3, 6)

SubsystemIndex = Union[int, slice, str, Sequence[int], Sequence[str], np.ndarray]


class SubsystemShapeError(ValueError):
    """Subsystem arrays whose shapes do not fit together."""


def axis_indices(index: SubsystemIndex, n: int = len(AXES)) -> np.ndarray:
    """Positions on a subsystem axis of length n for a name, slice, int, or a sequence of them.

    Names refer to `AXES` and so need n = 6. Always returns a 1-D integer array, so that
    selecting with it keeps the subsystem axis.
    """
    if isinstance(index, slice):
        return np.arange(n)[index]
    if isinstance(index, (int, np.integer, str)):
        items = [index]
    elif isinstance(index, (Sequence, np.ndarray)):
        items = list(index)
    else:
        raise SubsystemShapeError(f"subsystem index {index!r} is not a name, slice, int or sequence")
    positions = []
    for item in items:
        if isinstance(item, str):
            if item not in AXES:
                raise SubsystemShapeError(f"unknown axis {item!r}; the axes are {', '.join(AXES)}")
            if n != len(AXES):
                raise SubsystemShapeError(
                    f"axis names refer to the {len(AXES)} AXES, but there are {n} subsystems here"
                )
            positions.append(AXES.index(item))
        elif isinstance(item, (int, np.integer)) and not isinstance(item, bool) and -n <= item < n:
            positions.append(int(item) % n)
        else:
            raise SubsystemShapeError(f"subsystem index {item!r} is not an axis name or in 0..{n - 1}")
    return np.asarray(positions, dtype=int)


def nominal_model(
    vehicle: NominalVehicle,
    x1: np.ndarray,
    x2: np.ndarray,
    rotor_relative_speed: float | np.ndarray = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Nominal F_i, G_i of x_{i,2}' = F_i + G_i U_i for the six subsystems (II.25-II.27).

    x1 = [x, y, z, phi, theta, psi] and x2 their rates, each (..., 6); Euler rates are taken
    as body rates as in the thesis model. `rotor_relative_speed` is Omega_r (..., ) [rad/s],
    the gyroscopic term, 0 when unknown. Returns F (..., 6) and G (..., 6); G_z = cos(phi)
    cos(theta)/m uses the roll and pitch in x1. U is in thesis units: forces [N] for x, y, z
    and U_phi, U_theta [N] (torque = l U), U_psi [N m].
    """
    x1 = np.asarray(x1, dtype=float)
    x2 = np.asarray(x2, dtype=float)
    if x1.shape[-1:] != (6,) or x2.shape != x1.shape:
        raise SubsystemShapeError(
            f"nominal_model needs x1 and x2 shaped (..., 6) alike, got {x1.shape} and {x2.shape}"
        )
    omega_r = np.asarray(rotor_relative_speed, dtype=float)
    ix, iy, iz = vehicle.ixx, vehicle.iyy, vehicle.izz
    jr = vehicle.rotor_inertia
    roll, pitch = x1[..., 3], x1[..., 4]
    roll_rate, pitch_rate, yaw_rate = x2[..., 3], x2[..., 4], x2[..., 5]

    f = np.zeros(x1.shape)
    f[..., 2] = -vehicle.gravity
    f[..., 3] = (iy - iz) / ix * pitch_rate * yaw_rate - jr * omega_r / ix * pitch_rate
    f[..., 4] = (iz - ix) / iy * roll_rate * yaw_rate + jr * omega_r / iy * roll_rate
    f[..., 5] = (ix - iy) / iz * roll_rate * pitch_rate

    g = np.empty(x1.shape)
    g[..., 0] = 1.0 / vehicle.mass
    g[..., 1] = 1.0 / vehicle.mass
    g[..., 2] = np.cos(roll) * np.cos(pitch) / vehicle.mass
    g[..., 3] = vehicle.arm / ix
    g[..., 4] = vehicle.arm / iy
    g[..., 5] = 1.0 / iz
    return f, g


@dataclass(frozen=True, eq=False)
class SubsystemInputs:
    """What every law reads each step, per subsystem, each array shaped (..., n) alike.

    x1, x2: measured output and its rate; yd, yd_dot, yd_ddot: the reference and its
    derivatives (analytic, or from the command filter for roll and pitch); f_nominal,
    g_nominal: the nominal model (`nominal_model`), which the model-free laws may ignore.
    u_lower, u_upper: bounds on U this step, set by the caller when the command limit is not a
    fixed box in U (the cascade's torque limits seen through `torque.torque_map`); a law with a
    command limit then clips to them instead of its own ±u_max and holds its integrators there.
    None: no such bounds.
    """

    x1: np.ndarray
    x2: np.ndarray
    yd: np.ndarray
    yd_dot: np.ndarray
    yd_ddot: np.ndarray
    f_nominal: np.ndarray
    g_nominal: np.ndarray
    u_lower: np.ndarray | None = None
    u_upper: np.ndarray | None = None

    def __post_init__(self) -> None:
        if (self.u_lower is None) != (self.u_upper is None):
            raise SubsystemShapeError("SubsystemInputs needs both u_lower and u_upper, or neither")
        shapes = {}
        for name in _INPUT_FIELDS if self.u_lower is None else _INPUT_FIELDS + _BOUND_FIELDS:
            value = np.asarray(getattr(self, name), dtype=float)
            object.__setattr__(self, name, value)
            shapes[name] = value.shape
        if len(set(shapes.values())) != 1:
            detail = ", ".join(f"{name} {shape}" for name, shape in shapes.items())
            raise SubsystemShapeError(f"SubsystemInputs arrays must share one shape; got {detail}")
        if self.x1.ndim == 0:
            raise SubsystemShapeError("SubsystemInputs arrays need a subsystem axis: shape (..., n)")

    @property
    def shape(self) -> tuple[int, ...]:
        """The common shape (..., n)."""
        return self.x1.shape

    @property
    def e1(self) -> np.ndarray:
        """Tracking error e1 = y_d - x1 (III.7)."""
        return self.yd - self.x1

    @property
    def e1_dot(self) -> np.ndarray:
        """Its rate from measurements, e1' = y_d' - x2 (no numeric derivative)."""
        return self.yd_dot - self.x2

    def select(self, index: SubsystemIndex) -> SubsystemInputs:
        """The inputs of a subset of the subsystems: axis names (six-subsystem inputs only),
        a slice such as `ATTITUDE`, or positions on the last axis."""
        idx = axis_indices(index, self.shape[-1])
        names = _INPUT_FIELDS if self.u_lower is None else _INPUT_FIELDS + _BOUND_FIELDS
        return SubsystemInputs(**{name: getattr(self, name)[..., idx] for name in names})


_BOUND_FIELDS = ("u_lower", "u_upper")
# built every control step per law group: dataclasses.fields() is not free
_INPUT_FIELDS = tuple(f.name for f in fields(SubsystemInputs) if f.name not in _BOUND_FIELDS)

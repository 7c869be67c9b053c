"""The six SISO subsystems of the thesis model (II.25-II.27) as the laws see them.

Subsystem order is always `AXES`; arrays of subsystem quantities are shaped (..., n) with the
subsystems on the last axis, so one code path serves the attitude rig (n = 3), free flight
(n = 6) and batches of independent runs (leading axes).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np
from numba import njit

from fcservice.control.vehicle import NominalVehicle

__all__ = [
    "AXES",
    "POSITION",
    "ATTITUDE",
    "SubsystemShapeError",
    "SubsystemInputs",
    "axis_indices",
    "authority_ratio",
    "hover_input_gains",
    "nominal_model",
]

AXES: tuple[str, ...] = ("x", "y", "z", "roll", "pitch", "yaw")
POSITION = slice(0, 3)
ATTITUDE = slice(3, 6)

SubsystemIndex = int | slice | str | Sequence[int] | Sequence[str] | np.ndarray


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
        raise SubsystemShapeError(f"nominal_model needs x1 and x2 shaped (..., 6) alike, got {x1.shape} and {x2.shape}")
    lead = x1.shape[:-1]
    omega_r = np.asarray(rotor_relative_speed, dtype=float)
    if omega_r.shape != lead:
        omega_r = np.broadcast_to(omega_r, lead).copy()
    f, g = _nominal_model_kernel(
        model_parameters(vehicle),
        np.ascontiguousarray(x1).reshape(-1, 6),
        np.ascontiguousarray(x2).reshape(-1, 6),
        np.ascontiguousarray(omega_r).reshape(-1),
    )
    return f.reshape(x1.shape), g.reshape(x1.shape)


def hover_input_gains(vehicle: NominalVehicle) -> np.ndarray:
    """G_i at hover (level, at rest), (6,) in AXES order: [1/m, 1/m, 1/m, l/I_x, l/I_y, 1/I_z]
    [1/kg, 1/kg, 1/kg, 1/(kg m), 1/(kg m), 1/(kg m²)] — the acceleration one unit of U gives."""
    return nominal_model(vehicle, np.zeros(6), np.zeros(6))[1]


def authority_ratio(vehicle: NominalVehicle) -> np.ndarray:
    """G_i(vehicle) / G_i(thesis vehicle) at hover, (6,) in AXES order: how much more
    acceleration a unit of U gives on this vehicle than on the one the presets were chosen on.

    The presets scale with it so that the closed loop keeps its bandwidths on any vehicle: a
    gain in U per unit of error (AFNN-DBC's λ2) is divided by it, a learning rate of Ĝ
    (NNFOBC's γ_G) multiplied by its square, a bound on Ĝ's weights multiplied by it
    (``docs/tuning.md``, presets from the vehicle). Exactly 1.0 on the thesis vehicle, so the
    presets keep their numbers there bit for bit.
    """
    ratio: np.ndarray = hover_input_gains(vehicle) / hover_input_gains(NominalVehicle())
    return ratio


def model_parameters(vehicle: NominalVehicle) -> np.ndarray:
    """The vehicle's numbers the kernels read (`nominal_row`), in one float array."""
    return np.array(
        [vehicle.mass, vehicle.gravity, vehicle.ixx, vehicle.iyy, vehicle.izz, vehicle.rotor_inertia, vehicle.arm]
    )


@njit(cache=True)
def nominal_row(
    parameters: np.ndarray,
    roll: float,
    pitch: float,
    roll_rate: float,
    pitch_rate: float,
    yaw_rate: float,
    omega_r: float,
) -> tuple[float, float, float, float, float, float, float, float, float, float, float, float]:
    """(F_1..F_6, G_1..G_6) of one vehicle state (II.25-II.27); `parameters` from
    `model_parameters`."""
    mass, gravity, ix, iy, iz, jr, arm = (
        parameters[0],
        parameters[1],
        parameters[2],
        parameters[3],
        parameters[4],
        parameters[5],
        parameters[6],
    )
    return (
        0.0,
        0.0,
        -gravity,
        (iy - iz) / ix * pitch_rate * yaw_rate - jr * omega_r / ix * pitch_rate,
        (iz - ix) / iy * roll_rate * yaw_rate + jr * omega_r / iy * roll_rate,
        (ix - iy) / iz * roll_rate * pitch_rate,
        1.0 / mass,
        1.0 / mass,
        math.cos(roll) * math.cos(pitch) / mass,
        arm / ix,
        arm / iy,
        1.0 / iz,
    )


@njit(cache=True)
def _nominal_model_kernel(
    parameters: np.ndarray, x1: np.ndarray, x2: np.ndarray, omega_r: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    runs = x1.shape[0]
    f, g = np.empty((runs, 6)), np.empty((runs, 6))
    for r in range(runs):
        (f[r, 0], f[r, 1], f[r, 2], f[r, 3], f[r, 4], f[r, 5], g[r, 0], g[r, 1], g[r, 2], g[r, 3], g[r, 4], g[r, 5]) = (
            nominal_row(parameters, x1[r, 3], x1[r, 4], x2[r, 3], x2[r, 4], x2[r, 5], omega_r[r])
        )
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

    @classmethod
    def trusted(
        cls,
        x1: np.ndarray,
        x2: np.ndarray,
        yd: np.ndarray,
        yd_dot: np.ndarray,
        yd_ddot: np.ndarray,
        f_nominal: np.ndarray,
        g_nominal: np.ndarray,
        u_lower: np.ndarray | None = None,
        u_upper: np.ndarray | None = None,
    ) -> SubsystemInputs:
        """Inputs from float arrays the caller has just made, all of one shape (..., n): no
        validation (the cascade builds two of these every step from its own kernels' output)."""
        inputs = object.__new__(cls)
        inputs.__dict__.update(
            x1=x1,
            x2=x2,
            yd=yd,
            yd_dot=yd_dot,
            yd_ddot=yd_ddot,
            f_nominal=f_nominal,
            g_nominal=g_nominal,
            u_lower=u_lower,
            u_upper=u_upper,
        )
        return inputs

    @property
    def shape(self) -> tuple[int, ...]:
        """The common shape (..., n)."""
        return self.x1.shape

    @property
    def e1(self) -> np.ndarray:
        """Tracking error e1 = y_d - x1 (III.7)."""
        e1: np.ndarray = self.yd - self.x1
        return e1

    @property
    def e1_dot(self) -> np.ndarray:
        """Its rate from measurements, e1' = y_d' - x2 (no numeric derivative)."""
        e1_dot: np.ndarray = self.yd_dot - self.x2
        return e1_dot

    def select(self, index: SubsystemIndex) -> SubsystemInputs:
        """The inputs of a subset of the subsystems: axis names (six-subsystem inputs only),
        a slice such as `ATTITUDE`, or positions on the last axis."""
        idx = axis_indices(index, self.shape[-1])
        names = _INPUT_FIELDS if self.u_lower is None else _INPUT_FIELDS + _BOUND_FIELDS
        return SubsystemInputs(**{name: getattr(self, name)[..., idx] for name in names})


_BOUND_FIELDS = ("u_lower", "u_upper")
# built every control step per law group: dataclasses.fields() is not free
_INPUT_FIELDS = tuple(f.name for f in fields(SubsystemInputs) if f.name not in _BOUND_FIELDS)

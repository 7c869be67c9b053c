"""The values that cross the public API of the controller library.

`VehicleState` and `Reference` go into `FlightController.update`, a `Command` comes out. All SI,
world frame NWU, body frame FLU, quaternions Hamilton (w, x, y, z) body→world (``model.md``).
Every array may carry leading batch axes (``(..., 3)``), which is how a batch of independent runs
is evaluated at once. Inputs are validated once, here, at the entry point; the laws trust them.

`LawDiagnostics` is what every law's ``step`` reports next to its command.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, TypeVar

import numpy as np

FloatArray = np.ndarray

_Record = TypeVar("_Record")

#: Largest accepted deviation of a quaternion's norm from 1 (the plant rejects the same).
QUATERNION_NORM_TOLERANCE = 1e-3


class ControlInputError(ValueError):
    """A state or reference that the controller cannot use (wrong shape, NaN/Inf, bad quaternion)."""


def _as_vectors(name: str, value: object, width: int) -> FloatArray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise ControlInputError(f"{name} must be numeric, got {value!r}") from error
    if array.ndim == 0 or array.shape[-1] != width:
        raise ControlInputError(f"{name} must have shape (..., {width}), got shape {array.shape}")
    if not np.isfinite(array).all():
        raise ControlInputError(f"{name} must be finite, got {array}")
    return array


def _as_scalars(name: str, value: object) -> FloatArray:
    try:
        array = np.asarray(value, dtype=float)
    except (TypeError, ValueError) as error:
        raise ControlInputError(f"{name} must be numeric, got {value!r}") from error
    if not np.isfinite(array).all():
        raise ControlInputError(f"{name} must be finite, got {array}")
    return array


def _format(value: object) -> str:
    if isinstance(value, np.ndarray):
        return np.array2string(value, precision=4, suppress_small=True, separator=", ")
    return repr(value)


def _readable_repr(obj: Any) -> str:
    parts = ", ".join(f"{f.name}={_format(getattr(obj, f.name))}" for f in fields(obj) if f.init)
    return f"{type(obj).__name__}({parts})"


def trusted_record(cls: type[_Record], **values: object) -> _Record:
    """An instance of the frozen dataclass `cls` with these field values, without running its
    ``__init__`` (for records the controller builds every step from values it has just made;
    the dataclass's own constructor stays the public, checked way)."""
    record = object.__new__(cls)
    record.__dict__.update(values)
    return record


def _batch_shape(name: str, shapes: list[tuple[int, ...]]) -> tuple[int, ...]:
    if all(shape == shapes[0] for shape in shapes):  # the common case, at a fraction of the cost
        return shapes[0]
    try:
        return np.broadcast_shapes(*shapes)
    except ValueError as error:
        raise ControlInputError(f"{name}: batch shapes do not agree: {shapes}") from error


@dataclass(frozen=True, repr=False)
class VehicleState:
    """The measured vehicle state.

    position [m] and velocity [m/s] in the world frame (NWU), quaternion (w, x, y, z) body→world
    (normalised here; rejected if its norm is off 1 by more than 1e-3), body_rates [rad/s] (FLU).
    """

    position: FloatArray
    velocity: FloatArray
    quaternion: FloatArray
    body_rates: FloatArray
    #: The leading batch axes shared by all fields (``()`` for a single vehicle).
    batch_shape: tuple[int, ...] = field(init=False, compare=False)

    def __post_init__(self) -> None:
        object.__setattr__(self, "position", _as_vectors("position", self.position, 3))
        object.__setattr__(self, "velocity", _as_vectors("velocity", self.velocity, 3))
        object.__setattr__(self, "body_rates", _as_vectors("body_rates", self.body_rates, 3))
        quaternion = _as_vectors("quaternion", self.quaternion, 4)
        norm = np.sqrt((quaternion * quaternion).sum(axis=-1, keepdims=True))
        if (np.abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE).any():
            raise ControlInputError(f"quaternion must be a unit quaternion (w, x, y, z), got norm {np.squeeze(norm)}")
        object.__setattr__(self, "quaternion", quaternion / norm)
        object.__setattr__(
            self,
            "batch_shape",
            _batch_shape(
                "VehicleState",
                [a.shape[:-1] for a in (self.position, self.velocity, self.quaternion, self.body_rates)],
            ),
        )

    __repr__ = _readable_repr


@dataclass(frozen=True, repr=False)
class Reference:
    """What the vehicle should do now, with analytic derivatives.

    Free flight: position [m], velocity [m/s], acceleration [m/s²] (world NWU; velocity and
    acceleration default to zero) and yaw ψ_d [rad] with its rate and acceleration.

    Attitude-only test rig (chapter III): give ``attitude`` (φ_d, θ_d, ψ_d) [rad] instead of a
    position, with ``attitude_rate`` and ``attitude_acceleration`` (default zero); then only the
    three attitude laws run and the output is torque.
    """

    position: FloatArray | None = None
    velocity: FloatArray | None = None
    acceleration: FloatArray | None = None
    yaw: FloatArray | float = 0.0
    yaw_rate: FloatArray | float = 0.0
    yaw_acceleration: FloatArray | float = 0.0
    attitude: FloatArray | None = None
    attitude_rate: FloatArray | None = None
    attitude_acceleration: FloatArray | None = None
    #: The leading batch axes shared by all fields (``()`` for a single vehicle).
    batch_shape: tuple[int, ...] = field(init=False, compare=False)

    def __post_init__(self) -> None:
        if (self.position is None) == (self.attitude is None):
            raise ControlInputError(
                "a Reference needs either a position (free flight) or an attitude (test rig), not both and not neither"
            )
        if self.position is not None:
            if self.attitude_rate is not None or self.attitude_acceleration is not None:
                raise ControlInputError("attitude_rate/attitude_acceleration need an attitude")
            position = _as_vectors("position", self.position, 3)
            object.__setattr__(self, "position", position)
            for name in ("velocity", "acceleration"):
                value = getattr(self, name)
                array = np.zeros(3) if value is None else _as_vectors(name, value, 3)
                object.__setattr__(self, name, array)
            for name in ("yaw", "yaw_rate", "yaw_acceleration"):
                object.__setattr__(self, name, _as_scalars(name, getattr(self, name)))
        else:
            if self.velocity is not None or self.acceleration is not None:
                raise ControlInputError("velocity/acceleration need a position; give attitude_rate")
            object.__setattr__(self, "attitude", _as_vectors("attitude", self.attitude, 3))
            for name in ("attitude_rate", "attitude_acceleration"):
                value = getattr(self, name)
                array = np.zeros(3) if value is None else _as_vectors(name, value, 3)
                object.__setattr__(self, name, array)
        # the vectors given, each an array by now
        vectors = (
            ("attitude", "attitude_rate", "attitude_acceleration")
            if self.is_attitude_only
            else ("position", "velocity", "acceleration")
        )
        shapes = [np.shape(getattr(self, n))[:-1] for n in vectors]
        if not self.is_attitude_only:
            shapes += [np.shape(getattr(self, n)) for n in ("yaw", "yaw_rate", "yaw_acceleration")]
        object.__setattr__(self, "batch_shape", _batch_shape("Reference", shapes))

    @property
    def is_attitude_only(self) -> bool:
        """True for a test-rig reference (attitude given, no position)."""
        return self.attitude is not None

    __repr__ = _readable_repr


@dataclass(frozen=True, repr=False)
class Diagnostics:
    """What happened inside one controller update (plain data, for telemetry and tests).

    law, preset: the active law and preset. tilt_clipped / thrust_clipped: II.29's clips engaged.
    torque_clipped (..., 3): a torque hit the vehicle's limit (torque output). adaptive_norm
    (..., 6): per subsystem (AXES order) the norm of the law's adaptive parameters (0 when the law
    has none or the subsystem did not run). switch_offset (..., 6): the command minus the active
    law's own U while a switch's cross-fade is in progress (0 otherwise). dt [s]: the interval
    this step integrated over (the time since the previous state, rounded and bounded:
    ``cascade.step_interval``).
    """

    law: str
    preset: str
    tilt_clipped: FloatArray
    thrust_clipped: FloatArray
    torque_clipped: FloatArray
    adaptive_norm: FloatArray
    switch_offset: FloatArray
    dt: float = 0.0

    __repr__ = _readable_repr


@dataclass(frozen=True, repr=False)
class Command:
    """The controller's output for one step.

    thrust: U_z [N] along +z body. torque: body torques [N m] (torque output, else None; near
    level flight ≈ [l·U_φ, l·U_θ, U_ψ], in general `fcservice.control.torque.torque_map`).
    attitude: the attitude target quaternion (w, x, y, z) body→world and body_rates its
    feed-forward [rad/s] (attitude output, else None). u: all six U_i in AXES order (forces [N]
    for x, y, z, φ, θ; torque [N m] for ψ; zero where a subsystem did not run).
    attitude_reference: (φ_d, θ_d, ψ_d) [rad] after II.29 and the command filter.
    """

    thrust: FloatArray
    torque: FloatArray | None
    attitude: FloatArray | None
    body_rates: FloatArray | None
    u: FloatArray
    attitude_reference: FloatArray
    diagnostics: Diagnostics

    __repr__ = _readable_repr


@dataclass(frozen=True, repr=False)
class LawDiagnostics:
    """What a law's ``step`` reports besides U: adaptive_norm (..., n), the norm of its adaptive
    parameters per subsystem (zeros for a law without adaptation)."""

    adaptive_norm: FloatArray

    __repr__ = _readable_repr

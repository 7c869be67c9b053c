"""The flight log: what the service did at each control tick, as arrays over scenario time.

This module is the contract between the service (which records it) and the evaluation (which
computes metrics and plots from it). The service writes one ``DEBUG_FLOAT_ARRAY`` named
``FCTICK`` into the ``.tlog`` per control tick of scenario time, and one named ``FCMETA`` when
scenario time starts, so a ``.tlog`` alone is enough to rebuild a `FlightLog`
(`read_flight_log`), and the tlog stays readable by mavlogdump.py / MAVExplorer.

FCTICK layout (``time_usec`` = scenario time in µs, ``array_id`` = the FC_CTRL id of the law
that computed the row, or `AUTOPILOT_BASELINE_ID` when the autopilot's own position controller
flew it (``fcservice run --baseline autopilot``), ``data`` = the row)::

    data[0:6]    y       measured x, y, z [m] (NWU), φ, θ, ψ [rad] (ZYX, FLU -> NWU)
    data[6:12]   y_ref   x_d, y_d, z_d, φ_d, θ_d (II.29), ψ_d
    data[12:18]  u       U_x, U_y, U_z [N], U_φ, U_θ [N], U_ψ [N m]; NaN where not computed
    data[18]     clipped 1.0 when the setpoint is not what the law computed (`fcservice.setpoint`)
    data[19]     compute_time [s] of the control step

FCMETA layout (``time_usec`` = 0, ``array_id`` = FCMETA_VERSION)::

    data[0] scenario index in `plant.scenario.scenario_names()` (−1: none, holding)
    data[1] FC_OUTPUT (0 attitude, 1 torque)   data[2] FC_PRESET (0 thesis, 1 tuned)
    data[3] control rate [Hz]
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

TICK_NAME = "FCTICK"
META_NAME = "FCMETA"
FCMETA_VERSION = 1
PRESET_NAMES = ("thesis", "tuned")

_Y = slice(0, 6)
_Y_REF = slice(6, 12)
_U = slice(12, 18)
_CLIPPED = 18
_COMPUTE_TIME = 19
ROW_WIDTH = 20
#: The FCTICK law id of a tick flown by the autopilot's own position controller, not a thesis
#: law (outside FC_CTRL's range 0..7; DEBUG_FLOAT_ARRAY.array_id is a uint16).
AUTOPILOT_BASELINE_ID = 255
AUTOPILOT_BASELINE = "autopilot"
_MAVLINK_ARRAY_LENGTH = 58  # DEBUG_FLOAT_ARRAY.data is float[58]; MAVLink 2 trims the zeros


class FlightLogError(ValueError):
    """A tlog that holds no flight of this service, or arrays that do not fit together."""


@dataclass(frozen=True)
class FlightLog:
    """A flight sampled at the control rate over scenario time (N samples).

    Attributes
    ----------
    t : (N,) scenario time [s]
    y : (N, 6) measured x, y, z [m], φ, θ, ψ [rad], world NWU, ZYX Euler
    y_ref : (N, 6) references; φ_d, θ_d are the cascade's (II.29)
    u : (N, 6) U_x, U_y, U_z [N], U_φ, U_θ [N], U_ψ [N m] (NaN where not computed)
    law : (N,) FC_CTRL id of the law that computed each sample
    clipped : (N,) tilt or thrust was clipped
    compute_time : (N,) duration of the control step [s]
    meta : scenario (name or None), laws (names flown, in order), output, preset, rate_hz
    """

    t: np.ndarray
    y: np.ndarray
    y_ref: np.ndarray
    u: np.ndarray
    law: np.ndarray
    clipped: np.ndarray
    compute_time: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        n = self.t.shape[0]
        shapes = {
            "t": (self.t.shape, (n,)),
            "y": (self.y.shape, (n, 6)),
            "y_ref": (self.y_ref.shape, (n, 6)),
            "u": (self.u.shape, (n, 6)),
            "law": (self.law.shape, (n,)),
            "clipped": (self.clipped.shape, (n,)),
            "compute_time": (self.compute_time.shape, (n,)),
        }
        for name, (got, want) in shapes.items():
            if got != want:
                raise FlightLogError(f"FlightLog.{name} has shape {got}, expected {want}")

    def __len__(self) -> int:
        return int(self.t.shape[0])

    def between(self, t_from: float, t_to: float) -> FlightLog:
        """The samples with t_from ≤ t < t_to (same meta), e.g. scenario time [0, T)."""
        keep = (self.t >= t_from) & (self.t < t_to)
        return FlightLog(t=self.t[keep], y=self.y[keep], y_ref=self.y_ref[keep], u=self.u[keep],
                         law=self.law[keep], clipped=self.clipped[keep],
                         compute_time=self.compute_time[keep], meta=self.meta)


def controller_name(law: int) -> str:
    """The name of an FCTICK law id: a law's, or `AUTOPILOT_BASELINE` for the autopilot's own."""
    from fcservice.control.laws import law_name

    return AUTOPILOT_BASELINE if law == AUTOPILOT_BASELINE_ID else law_name(law)


def laws_flown(law_ids: np.ndarray) -> list[str]:
    """Names of the laws in the order they were first flown (a switch back repeats a name)."""
    ids = np.asarray(law_ids, dtype=int)
    if ids.size == 0:
        return []
    changes = np.flatnonzero(np.diff(ids)) + 1
    return [controller_name(int(i)) for i in ids[np.concatenate(([0], changes))]]


def _scenario_name(index: int) -> str | None:
    if index < 0:
        return None
    from plant.scenario import scenario_names

    names = scenario_names()
    return names[index] if index < len(names) else None


def build_meta(scenario_index: int, output: int, preset: int, rate_hz: float,
               law_ids: np.ndarray) -> dict[str, Any]:
    """The `FlightLog.meta` dict from the FCMETA values and the law column."""
    from fcservice.control.cascade import OUTPUTS as OUTPUT_NAMES

    return {
        "scenario": _scenario_name(int(scenario_index)),
        "laws": laws_flown(law_ids),
        "output": OUTPUT_NAMES[int(output)] if 0 <= int(output) < len(OUTPUT_NAMES) else None,
        "preset": PRESET_NAMES[int(preset)] if 0 <= int(preset) < len(PRESET_NAMES) else None,
        "rate_hz": float(rate_hz),
    }


def _padded(values: Sequence[float]) -> list[float]:
    return list(values) + [0.0] * (_MAVLINK_ARRAY_LENGTH - len(values))


@dataclass(frozen=True)
class TickSample:
    """One control tick as every record of it sees it (flight log, telemetry, metrics):
    scenario time `t` [s], the FC_CTRL id of the law that computed it, and the FCTICK columns
    y, y_ref, u (6 each, NaN where not computed), clipped (`fcservice.setpoint`), compute_time."""

    t: float
    law: int
    y: np.ndarray
    y_ref: np.ndarray
    u: np.ndarray
    clipped: bool
    compute_time: float


def tick_sample(t: float, law: int, position: np.ndarray, euler: np.ndarray, reference: Any,
                command: Any, clipped: bool, compute_time: float) -> TickSample:
    """The sample of a tick: the measured `position` (NWU) and ZYX `euler` angles, the
    reference's position (NaN on the gimbal rig), the attitude reference after II.29 and the
    command filter, and the six U_i — U_φ, U_θ, U_ψ NaN in attitude output (the vehicle's own
    attitude loop computed those), U_x, U_y, U_z NaN on the rig (no position loop ran).
    `command` None: the autopilot's own position controller flew the tick (the baseline), so
    only ψ_d is known of the attitude reference and no U_i."""
    y = np.empty(6)
    y[:3] = position
    y[3:] = euler
    y_ref = np.full(6, np.nan)
    if not reference.is_attitude_only:
        y_ref[:3] = reference.position
    if command is None:
        y_ref[5] = float(reference.yaw)
        return TickSample(float(t), int(law), y, y_ref, np.full(6, np.nan), bool(clipped), float(compute_time))
    y_ref[3:] = command.attitude_reference
    u = np.array(command.u, dtype=float)
    if command.torque is None:
        u[3:] = np.nan
    if reference.is_attitude_only:
        u[:3] = np.nan
    return TickSample(float(t), int(law), y, y_ref, u, bool(clipped), float(compute_time))


def _row(sample: TickSample, row: np.ndarray) -> np.ndarray:
    row[_Y] = sample.y
    row[_Y_REF] = sample.y_ref
    row[_U] = sample.u
    row[_CLIPPED] = 1.0 if sample.clipped else 0.0
    row[_COMPUTE_TIME] = sample.compute_time
    return row


def encode_tick(mav: Any, sample: TickSample) -> Any:
    """One control tick as a ``DEBUG_FLOAT_ARRAY`` named FCTICK (layout: module docstring).

    `mav` is a pymavlink ``MAVLink`` codec (``link.mav``); ``sample.t`` ≥ 0 is scenario time [s].
    """
    row = _row(sample, np.empty(ROW_WIDTH))
    return mav.debug_float_array_encode(
        int(round(max(sample.t, 0.0) * 1e6)), TICK_NAME.encode(), sample.law, _padded(row.tolist())
    )


def encode_meta(mav: Any, scenario_index: int, output: int, preset: int, rate_hz: float) -> Any:
    """The flight's settings as a ``DEBUG_FLOAT_ARRAY`` named FCMETA (layout: module docstring)."""
    return mav.debug_float_array_encode(
        0, META_NAME.encode(), FCMETA_VERSION,
        _padded([float(scenario_index), float(output), float(preset), float(rate_hz)]),
    )


class FlightLogRecorder:
    """Appends ticks into preallocated arrays (amortised O(1), no per-tick allocation of
    Python objects beyond the call) and builds the `FlightLog`."""

    def __init__(self, capacity: int = 1024) -> None:
        self._rows = np.empty((max(capacity, 1), ROW_WIDTH))
        self._t = np.empty(max(capacity, 1))
        self._law = np.empty(max(capacity, 1), dtype=np.int64)
        self._n = 0
        self.meta_values: tuple[int, int, int, float] = (-1, 0, 0, float("nan"))

    def __len__(self) -> int:
        return self._n

    def set_meta(self, scenario_index: int, output: int, preset: int, rate_hz: float) -> None:
        self.meta_values = (int(scenario_index), int(output), int(preset), float(rate_hz))

    def _grow(self) -> None:
        capacity = 2 * self._rows.shape[0]
        self._rows = np.resize(self._rows, (capacity, ROW_WIDTH))
        self._t = np.resize(self._t, capacity)
        self._law = np.resize(self._law, capacity)

    def append_row(self, t: float, law: int, row: np.ndarray) -> None:
        """Append one FCTICK row (layout: module docstring)."""
        if self._n == self._rows.shape[0]:
            self._grow()
        self._t[self._n] = t
        self._law[self._n] = law
        self._rows[self._n] = row
        self._n += 1

    def append(self, sample: TickSample) -> None:
        """Append one tick."""
        if self._n == self._rows.shape[0]:
            self._grow()
        _row(sample, self._rows[self._n])
        self._t[self._n] = sample.t
        self._law[self._n] = sample.law
        self._n += 1

    def build(self) -> FlightLog:
        """The recorded ticks as a `FlightLog` (copies: the recorder may go on recording)."""
        n = self._n
        rows = self._rows[:n].copy()
        law = self._law[:n].copy()
        return FlightLog(
            t=self._t[:n].copy(),
            y=rows[:, _Y],
            y_ref=rows[:, _Y_REF],
            u=rows[:, _U],
            law=law,
            clipped=rows[:, _CLIPPED] > 0.5,
            compute_time=rows[:, _COMPUTE_TIME],
            meta=build_meta(*self.meta_values, law_ids=law),
        )


def flight_log_from_messages(messages: Iterable[Any]) -> FlightLog:
    """A `FlightLog` from decoded MAVLink messages (FCTICK / FCMETA; others are ignored).

    Each FCMETA starts scenario time again (the service restarts a scenario after a link
    loss): the log is the last attempt, from its FCMETA on.
    """
    recorder = FlightLogRecorder()
    for msg in messages:
        if msg.get_type() != "DEBUG_FLOAT_ARRAY":
            continue
        name = msg.name if isinstance(msg.name, str) else msg.name.decode(errors="replace")
        name = name.rstrip("\x00")
        if name == TICK_NAME:
            recorder.append_row(msg.time_usec * 1e-6, int(msg.array_id),
                                np.asarray(msg.data[:ROW_WIDTH], dtype=float))
        elif name == META_NAME:
            recorder = FlightLogRecorder()
            recorder.set_meta(int(msg.data[0]), int(msg.data[1]), int(msg.data[2]),
                              float(msg.data[3]))
    if len(recorder) == 0:
        raise FlightLogError("no FCTICK records: this log holds no flight of fcservice")
    return recorder.build()


def read_flight_log(tlog_path: str | Path) -> FlightLog:
    """The `FlightLog` the service wrote into a ``.tlog`` (see `encode_tick`)."""
    from plant.link import read_tlog

    path = Path(tlog_path)
    if not path.is_file():
        raise FlightLogError(f"no such tlog: {path}")
    return flight_log_from_messages(msg for _, msg in read_tlog(path))

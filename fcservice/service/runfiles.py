"""The run folder of one `fcservice run`: its name, the tlog, run.json, params.json, the report.

One folder per flight, OUT/<UTC time>-<scenario|hold>-<law>, made when the link opens (the tlog
records from the first frame). A run in which the vehicle was never heard flew nothing: its
folder is removed again, so only flights leave folders behind; everything else keeps run.json
with its result, even an aborted flight.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import shutil
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from fcservice.control.laws import PRESETS, law_name
from fcservice.service.params import ParamStore, save_params
from fcservice.setpoint import OUTPUTS
from plant.link import TlogWriter

if TYPE_CHECKING:
    from fcservice.service.app import FlightService

__all__ = ["RUN_FILE", "TLOG_FILE", "LOG_FILE", "run_folder", "run_summary", "RunFiles", "evaluate_run", "jsonable"]

RUN_FILE = "run.json"
TLOG_FILE = "flight.tlog"
LOG_FILE = "service.log"
log = logging.getLogger(__name__)


def run_folder(out_dir: Path, scenario: str | None, law: str) -> Path:
    """A new folder per flight: OUT/<UTC time>-<scenario|hold>-<law>."""
    stamp = datetime.now(UTC).strftime("%Y%m%dT%H%M%S.%fZ")
    return Path(out_dir) / f"{stamp}-{scenario or 'hold'}-{law}"


def jsonable(value: Any) -> Any:
    """A run summary's values as JSON-ready ones (numpy scalars and arrays, NaN → None)."""
    from fcservice.evaluation.metrics import jsonable as metrics_jsonable

    return metrics_jsonable(value)


class RunFiles:
    """The folder of one run and what goes in it."""

    def __init__(self, run_dir: Path) -> None:
        self.run_dir = run_dir
        self.tlog: TlogWriter | None = None
        self._log: logging.Handler | None = None

    def open_log(self) -> None:
        """service.log: the service's log records (``fcservice.*``) of this run, beside the console."""
        self._log = logging.FileHandler(self.run_dir / LOG_FILE)
        self._log.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(name)s: %(message)s"))
        logging.getLogger("fcservice").addHandler(self._log)

    def close_log(self) -> None:
        if self._log is not None:
            logging.getLogger("fcservice").removeHandler(self._log)
            self._log.close()
            self._log = None

    def open_tlog(self) -> TlogWriter:
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.tlog = TlogWriter(self.run_dir / TLOG_FILE)
        return self.tlog

    def close_tlog(self) -> None:
        if self.tlog is not None:
            self.tlog.close()

    def write(self, summary: dict[str, Any], store: ParamStore) -> None:
        """run.json (the summary) and params.json (every parameter's value at the end)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        (self.run_dir / RUN_FILE).write_text(json.dumps(jsonable(summary), indent=1, default=str))
        save_params(store, self.run_dir / "params.json")

    def discard(self) -> None:
        """Remove the folder: nothing was flown (or the link never opened)."""
        self.close_tlog()
        shutil.rmtree(self.run_dir, ignore_errors=True)
        log.info("run folder %s removed: nothing was flown", self.run_dir)


def run_summary(service: FlightService) -> dict[str, Any]:
    """What run.json holds: the result, what was flown and how, the vehicle's notes (what it
    cannot do), loop timing, link and telemetry counters, guard take-overs and every event."""
    state_rate = 1.0 / service.timing.period_mean if service.timing.period_count else None
    return {
        "result": service.result,
        "flown": service.mission.armed,  # armed in offboard by the service: something was flown
        "vehicle": service.options.vehicle_url,
        "autopilot": service.profile.name if service.profile is not None else None,
        "scenario": service.scenario_name,
        "law": service.options.baseline or law_name(int(service.store["FC_CTRL"])),
        "baseline": service.options.baseline,  # the autopilot's own controller flew it, no law
        "output": OUTPUTS[int(service.store["FC_OUTPUT"])],
        "preset": PRESETS[int(service.store["FC_PRESET"])],
        "rate_hz": int(service.store["FC_RATE_HZ"]),
        "state_rate_hz": state_rate,
        **service.notes,
        "timing": service.timing.summary(),
        "link": dataclasses.asdict(service.link.stats) if service.link is not None else None,
        "signing": service.options.signing_key is not None,
        "refused": dict(service.refused),
        "telemetry": service.telemetry.counters() if service.telemetry is not None else None,
        "guard_fallbacks": [e["guard"] for e in service.events if "guard" in e],
        "events": service.events,
    }


def evaluate_run(run_dir: Path, report: bool = True) -> tuple[dict[str, Any], Path | None]:
    """metrics.json (and, when asked, the report with its plots) of a run folder, from its
    tlog (fcservice.evaluation)."""
    from fcservice.evaluation.metrics import compute_metrics
    from fcservice.evaluation.report import RUN_FILE as REPORT_RUN_FILE
    from fcservice.evaluation.report import metrics_document, write_report
    from fcservice.flightlog import read_flight_log

    flight = read_flight_log(run_dir / TLOG_FILE)
    metrics = compute_metrics(flight)
    run_file = run_dir / REPORT_RUN_FILE
    settings = json.loads(run_file.read_text()) if run_file.is_file() else {}
    report_path = write_report(run_dir, flight, metrics, params=settings) if report else None
    payload = metrics_document(flight, metrics)
    (run_dir / "metrics.json").write_text(json.dumps(payload, indent=1))
    return payload, report_path

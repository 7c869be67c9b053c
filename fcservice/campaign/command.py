"""`fcservice campaign FILE`: fly a campaign file on Dask into a campaign folder, then report it.

Dask (`distributed`) and pyarrow are the optional extra ``[campaign]``: they are imported only
when the command runs, and a missing one is a one-line error saying what to install.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import json
import sys
from pathlib import Path

from fcservice.errors import UserError

__all__ = ["configure", "report_folder", "require_extra", "run"]

INSTALL_HINT = "pip install 'fcservice[campaign]'  (Dask distributed and pyarrow)"


def require_extra() -> None:
    """Raise a one-line `UserError` unless Dask distributed and pyarrow are installed."""
    missing = [name for name in ("distributed", "pyarrow") if importlib.util.find_spec(name) is None]
    if missing:
        raise UserError(f"campaigns need {' and '.join(missing)}: {INSTALL_HINT}")


def configure(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("file", metavar="FILE",
                        help="a campaign .toml, or the name of a shipped one (e.g. robustness)")
    parser.add_argument("--out", type=Path, default=None,
                        help="campaign folder (default: runs/campaign-<name>); rerun to resume")
    parser.add_argument("--scheduler", default=None, metavar="ADDRESS",
                        help="an existing Dask scheduler (tcp://HOST:8786); default: a local cluster")
    parser.add_argument("--workers", type=int, default=None,
                        help="local cluster worker processes (default: one per core)")
    parser.add_argument("--samples", type=int, default=None, help="override the file's samples")
    parser.add_argument("--duration", type=float, default=None, help="override the flight duration [s]")
    parser.add_argument("--chunk", type=int, default=None, help="override the runs per chunk")
    parser.add_argument("--no-report", action="store_true", help="only fly: no summary, no figures")


def run(args: argparse.Namespace) -> int:
    require_extra()
    from fcservice.campaign.engine import fly
    from fcservice.campaign.results import CAMPAIGN_FILE
    from fcservice.campaign.spec import load_campaign

    campaign = load_campaign(args.file)
    overrides = {"samples": args.samples, "duration": args.duration, "chunk": args.chunk}
    for key, value in overrides.items():
        if value is not None and not value > 0:
            raise UserError(f"--{key} must be positive, not {value}")
    if args.workers is not None and args.workers < 1:
        raise UserError(f"--workers must be at least 1, not {args.workers}")
    campaign = dataclasses.replace(campaign, _points={},
                                   **{k: v for k, v in overrides.items() if v is not None})
    folder = args.out if args.out is not None else Path("runs") / f"campaign-{campaign.name}"
    folder.mkdir(parents=True, exist_ok=True)
    record = folder / CAMPAIGN_FILE
    settings = {"file": str(Path(campaign.source).resolve()), **{k: v for k, v in overrides.items()}}
    if record.is_file() and json.loads(record.read_text()) != settings:
        raise UserError(f"{folder} holds another campaign (or other overrides); use another --out")
    record.write_text(json.dumps(settings, indent=2))   # before any chunk lands: the folder says what it holds
    path = fly(campaign, folder, scheduler=args.scheduler, workers=args.workers)
    print(f"{path}: {campaign.samples * len(campaign.laws) * len(campaign.scenarios) * len(campaign.vehicles)} runs",
          file=sys.stderr)
    if not args.no_report:
        report_folder(folder)
    return 0


def report_folder(folder: Path) -> None:
    """Write and print a campaign folder's report (`fcservice report FOLDER` comes here too)."""
    require_extra()
    from fcservice.campaign.engine import RUNS_FILE
    from fcservice.campaign.results import write_report

    if not (folder / RUNS_FILE).is_file():
        raise UserError(f"{folder} holds no {RUNS_FILE} yet: fly it with fcservice campaign")
    report = write_report(folder)
    print(f"report: {report}")
    print(report.read_text())

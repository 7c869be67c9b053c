"""The `fcservice` command: one subcommand per module, each with `configure` and `run`."""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from fcservice.errors import UserError
from plant.kernel_cache import use_kernel_cache

# subcommand -> (module, one-line help). `fcservice --help` imports none of them; a command's
# module is imported only when that command is named (to configure its options, then run it).
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("fcservice.demo", "fly a scenario against a lockstep plant and write a run folder"),
    "run": ("fcservice.service.cli", "run the flight-control service against a vehicle"),
    "sim": ("fcservice.evaluation.sim", "one scenario x law in-process, no MAVLink"),
    "eval": ("fcservice.evaluation.matrix", "the scenario x law evaluation matrix"),
    "report": ("fcservice.evaluation.report", "metrics and plots from a run folder or a .tlog"),
    "bench": ("fcservice.bench", "benchmarks of the control step, simulator and MAVLink loop"),
    "flights": (
        "fcservice.evaluation.flights_cli",
        "laws x scenarios on real vehicles, beside the autopilot's controller",
    ),
    "campaign": ("fcservice.campaign.command", "a Monte Carlo robustness campaign on Dask (extra [campaign])"),
}

# The packages whose numba kernels fcservice runs (the laws' kernels call `plant.frames`'): the
# key of its kernel cache, set up before a command's module is imported.
KERNEL_PACKAGES = ("fcservice", "plant")


def chosen_command(argv: Sequence[str]) -> str | None:
    """The subcommand named on the command line (the first word that is not an option), if any."""
    first = next((word for word in argv if not word.startswith("-")), None)
    return first if first in SUBCOMMANDS else None


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser: every subcommand by name and help; only `command`'s module is imported, to
    add its options."""
    parser = argparse.ArgumentParser(
        prog="fcservice",
        description="Adaptive and robust quadrotor flight control over MAVLink.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        if name == command:
            importlib.import_module(module_name).configure(sub_parser)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    command = chosen_command(argv)
    if command is not None:
        use_kernel_cache(*KERNEL_PACKAGES)
    parser = build_parser(command)
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(importlib.import_module(SUBCOMMANDS[args.command][0]).run(args) or 0)
    except UserError as exc:
        print(f"fcservice {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fcservice {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

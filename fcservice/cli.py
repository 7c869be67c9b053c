"""The `fcservice` command: one subcommand per module, each with `configure` and `run`."""

from __future__ import annotations

import argparse
import importlib
import sys

from fcservice.errors import UserError

# subcommand -> (module, one-line help). Modules are imported only when their command runs,
# so `fcservice --help` stays fast and a broken optional piece cannot break the others.
SUBCOMMANDS: dict[str, tuple[str, str]] = {
    "demo": ("fcservice.demo", "fly a scenario against a lockstep plant and write a run folder"),
    "run": ("fcservice.service.cli", "run the flight-control service against a vehicle"),
    "sim": ("fcservice.evaluation.sim", "one scenario x law in-process, no MAVLink"),
    "eval": ("fcservice.evaluation.matrix", "the scenario x law evaluation matrix"),
    "report": ("fcservice.evaluation.report", "metrics and plots from a run folder or a .tlog"),
    "bench": ("fcservice.bench", "benchmarks of the control step, simulator and MAVLink loop"),
}


def build_parser() -> tuple[argparse.ArgumentParser, dict[str, object]]:
    parser = argparse.ArgumentParser(
        prog="fcservice",
        description="Adaptive and robust quadrotor flight control over MAVLink.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    modules: dict[str, object] = {}
    for name, (module_name, help_text) in SUBCOMMANDS.items():
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue  # not built yet
        sub_parser = sub.add_parser(name, help=help_text, description=help_text)
        module.configure(sub_parser)  # type: ignore[attr-defined]
        modules[name] = module
    return parser, modules


def main(argv: list[str] | None = None) -> int:
    parser, modules = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 2
    try:
        return int(modules[args.command].run(args) or 0)  # type: ignore[attr-defined]
    except UserError as exc:
        print(f"fcservice {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"fcservice {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())

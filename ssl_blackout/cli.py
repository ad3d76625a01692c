"""The ``ssl-blackout`` command line. A thin layer: each subcommand lives in the module that owns the
work and registers itself through ``register(groups)``; heavy imports happen inside the handlers."""

from __future__ import annotations

import argparse
import importlib
import sys

GROUPS: dict[str, str] = {
    "calibrate": "calibrate the onboard camera (intrinsics, extrinsics, ground regression)",
    "train": "train a detector or a policy",
    "eval": "evaluate the detector or the localisation",
}

# Modules that add subcommands, in help order. Each defines register(groups: dict[str | None, subparsers]).
COMMAND_MODULES: tuple[str, ...] = (
    "ssl_blackout_env.demo_cli",
    "perception.calibration_cli",
    "perception.localization_cli",
    "perception.detector_cli",
    "policies.cli",
    "hardware.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ssl-blackout",
        description="Simulator, onboard perception and policies for the RoboCup SSL Vision Blackout challenge.",
    )
    top = parser.add_subparsers(dest="command", metavar="COMMAND")
    groups: dict[str | None, argparse._SubParsersAction] = {None: top}
    for name, help_text in GROUPS.items():
        group = top.add_parser(name, help=help_text, description=help_text)
        groups[name] = group.add_subparsers(dest=f"{name}_command", metavar="WHAT")
        group.set_defaults(func=lambda args, _g=group: (_g.print_help(), 2)[1])
    for module_name in COMMAND_MODULES:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name == module_name:
                continue  # that part of the project is not installed in this checkout
            raise
        module.register(groups)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not hasattr(args, "func"):
        parser.print_help()
        return 2
    try:
        result = args.func(args)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, FileNotFoundError, OSError) as exc:
        print(f"ssl-blackout: error: {exc}", file=sys.stderr)
        return 2
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())

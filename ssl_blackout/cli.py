"""The ``ssl-blackout`` command line. A thin layer above all others: each subcommand lives in the module
that owns the work and registers itself through ``register(groups)``; this module imports those modules
explicitly, so no layer names a higher one. Heavy imports happen inside the handlers.

On a robot without the simulator (no gymnasium or pymunk) the commands that run it (``demo``, ``benchmark``,
``train policy``) are left out and the detector's ``--synthetic`` options say what they need; the others work."""

from __future__ import annotations

import argparse
import importlib.util
import sys

from hardware import cli as hardware_cli
from perception import ball_cli, calibration_cli, detector_cli, localization_cli

GROUPS: dict[str, str] = {
    "calibrate": "calibrate the onboard camera (intrinsics, extrinsics, ground regression) and the ball model",
    "train": "train a detector or a policy",
    "eval": "evaluate the detector or the localisation",
}

SIMULATOR_PACKAGES = ("gymnasium", "pymunk")


def simulator_installed() -> bool:
    """Whether the simulator's packages import here (a robot may have only perception and hardware's)."""
    try:
        return all(importlib.util.find_spec(name) is not None for name in SIMULATOR_PACKAGES)
    except ModuleNotFoundError:
        return False


def rendered_frames(n: int, seed):
    """The simulator's labelled frames for the detector (``perception.detector_train.SyntheticFrames``)."""
    if not simulator_installed():
        raise ValueError(f"rendered frames need the simulator ({', '.join(SIMULATOR_PACKAGES)}) installed")
    from ssl_blackout_env.synthetic_frames import render_items

    return render_items(n, seed)


def registrations() -> list:
    """Each layer's ``register(groups)``, in help order; without the simulator, not the simulator's ``demo``
    nor the policies' commands (benchmark, training), which run it."""
    with_simulator = []
    if simulator_installed():
        from policies import cli as policies_cli
        from ssl_blackout_env import demo_cli

        with_simulator = [demo_cli.register, policies_cli.register]
    return [
        *with_simulator[:1],
        calibration_cli.register,
        ball_cli.register,
        localization_cli.register,
        lambda groups: detector_cli.register(groups, synthetic_frames=rendered_frames),
        *with_simulator[1:],
        hardware_cli.register,
    ]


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
    for register in registrations():
        register(groups)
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

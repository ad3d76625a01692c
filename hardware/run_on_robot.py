#!/usr/bin/env python3
"""The robot program: camera -> perception -> policy -> robot link, at the camera's rate.

    python hardware/run_on_robot.py --config robot.toml        # on the robot (Jetson)
    python hardware/run_on_robot.py --sim --task grab_ball     # one trial against the simulator
    python hardware/run_on_robot.py --replay runs/<run>        # replay a recorded run

Same arguments as ``ssl-blackout run`` (see ``hardware/cli.py``); exits 0 only when the trial succeeded.
"""

import sys
from pathlib import Path

if __package__ in (None, ""):  # run as a script: make the repository importable
    sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from hardware.cli import main  # noqa: E402

if __name__ == "__main__":
    sys.exit(main())

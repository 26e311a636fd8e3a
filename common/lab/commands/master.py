"""teleop master: the master process (master/process.py) with its device's free-motion calibration.

The process is a role and imports only the floor; the calibration steps both stations
(common/lab/calibration.py), so it sits on the roof, and this launcher hands it to the process:
``master.process.run(args, device_force_model)``.
"""

from __future__ import annotations

import argparse

from master import process
from master.process import EXAMPLE, HELP, configure  # noqa: F401 (the subcommand's interface, common/lab/cli.py)


def run(args: argparse.Namespace) -> int:
    from common.lab.calibration import device_force_model  # numpy and both stations: when a process runs, not for --help

    return process.run(args, device_force_model)

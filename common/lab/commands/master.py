"""teleop master: the master process (master/process.py) with its device's free-motion calibration.

The process is a role and imports only the floor; the calibration steps both stations
(common/lab/calibration.py), so it sits on the roof, and this launcher hands it to the process:
``master.process.run(args, calibrated)``.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING

from master import process
from master.process import EXAMPLE, HELP, configure  # noqa: F401 (the subcommand's interface, common/lab/cli.py)

if TYPE_CHECKING:
    from common.force_estimate import ForceModel
    from common.params import Scenario


def calibrated(s: Scenario) -> ForceModel:
    """The device's calibrated force model; the calibration (numpy, both stations) is imported only by a bilateral
    run, the one that asks for it."""
    from common.lab.calibration import device_force_model

    return device_force_model(s)


def run(args: argparse.Namespace) -> int:
    return process.run(args, calibrated)

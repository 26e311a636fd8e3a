"""Motor drives: the hardware boundary (interface.py) and the simulated linear motor (simulated.py, with
its plant, wall, disturbance and encoder models), which the lockstep simulator and the slave process both step."""

import common  # noqa: F401  (first: the build guard, common/__init__.py)

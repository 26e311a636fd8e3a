"""The slave process: drive, DOB, virtual slave with the discrete-time SMC, and its supervisor."""

import common  # noqa: F401  (first: the build guard, common/__init__.py)

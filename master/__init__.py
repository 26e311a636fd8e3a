"""The master process: reference or operator, position controller, CDOB, and its supervisor."""

import common  # noqa: F401  (first: the build guard, common/__init__.py)

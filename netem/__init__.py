"""The delay-injecting relay: delay profiles, delay lines and the relay process."""

import common  # noqa: F401  (first: the build guard, common/__init__.py)

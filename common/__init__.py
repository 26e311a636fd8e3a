"""Code shared by the master, slave and relay processes and the lockstep simulator.

Importing it installs the build guard (common/build_info.py): a compiled module whose source changed
since the build is not used; every package's __init__ imports this one first.
"""

from common.build_info import install_guard as _install_guard

_install_guard()

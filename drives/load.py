"""A load on a motor: the forces that oppose its drive force, as the plant (drives/plant.py) integrates them.

    F_load(x, x', t) = force_n(x, x') + at(t)

``force_n`` is the state-dependent part (a contact model, drives/environment.py; an operator's hand
spring and damper) and ``at`` the time-dependent part (a disturbance, drives/disturbance.py; the pull of
an operator's intention). The plant takes one load for each slot and calls only that slot's part; a
class models the parts it has, the other is zero. A base class, so that the compiled build calls the
slots natively (a native subclass of it: every load the project builds is one).
"""

from __future__ import annotations


class Load:
    __slots__ = ()

    def force_n(self, x: float, v: float) -> float:
        """The state-dependent force at position x and velocity v (N, opposing +x drive)."""
        return 0.0

    def at(self, t_s: float) -> float:
        """The time-dependent force at t_s (N, opposing +x drive)."""
        return 0.0

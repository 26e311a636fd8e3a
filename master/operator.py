"""The operator's hand on the master device (issue 12, item 1).

The hand grasps the device (its mass m_h moves with it) and is pulled toward the intended trajectory
x_int(t) by the arm's stiffness k_h and damping b_h; the intention is one of the reference generators
of master/reference.py. The force the hand applies to the device (+x positive):

    F_h = k_h (x_int - x) + b_h (v_int - v) - m_h x''

Rather than feeding the acceleration-dependent term back (an algebraic loop inside the integrator),
the hand mass is added to the moving mass, which is the same equation:

    (m_dev + m_h) x'' = K_t I - b x' - F_c sgn(x') + k_h (x_int - x) + b_h (v_int - v)

:func:`device_with_hand` gives the device parameters with the hand mass included, and an
:class:`Operator` is the two load hooks slave.plant.LinearMotor takes, evaluated at every sub-step:
``force_n(x, v) = k_h x + b_h v`` (the environment slot, subtracted) and ``at(t) = -(k_h x_int(t) +
b_h v_int(t))`` (the external-force slot, subtracted), so that the intention is exact within the
period rather than held. ``hand_force_n`` is F_h itself, for telemetry and the metrics.

With ``[operator] approach`` the intention is an ExploratoryApproach (master/reference.py): the arm feels the
wall when its own force k_h (x_int - x) + b_h (v_int - v), from the device's state at the sub-step, reaches
approach_feel_force_n, and the approach is released (at() checks it at every sub-step); so it is when the
intention is approach_depth_m past approach_from_m with no wall felt.

Defaults (OperatorParams): m_h = 0.3 kg, k_h = 1000 N/m, b_h = 20 N s/m, a firm grasp of a stylus-
type handle; published arm/hand end-point impedances span roughly 0.1-2 kg, 100-2000 N/m and
2-30 N s/m depending on grip and co-contraction, and the tests use values across that range.
"""

from __future__ import annotations

import dataclasses

from common.params.motion import PlantParams
from common.params.bilateral import OperatorParams
from drives.load import Load
from master.reference import ExploratoryApproach, Reference


def device_with_hand(device: PlantParams, p: OperatorParams) -> PlantParams:
    """The master device's true parameters with the hand's mass moving with it."""
    return dataclasses.replace(device, mass_kg=device.mass_kg + p.hand_mass_kg)


class Operator(Load):
    __slots__ = ("m_h", "k_h", "b_h", "intention", "feel_force_n", "explore_to_m", "_x", "_v")

    def __init__(self, p: OperatorParams, intention: Reference):
        self.m_h = p.hand_mass_kg
        self.k_h = p.hand_stiffness_n_per_m
        self.b_h = p.hand_damping_n_s_per_m
        self.intention = intention  # .position(t), .velocity(t)
        self.feel_force_n = p.approach_feel_force_n
        self.explore_to_m = p.approach_from_m + p.approach_depth_m
        self._x = 0.0  # the device's state at the last sub-step (force_n comes before at in each)
        self._v = 0.0

    # LinearMotor's environment slot: subtracted from the drive force.
    def force_n(self, x_m: float, v_m_per_s: float) -> float:
        self._x, self._v = x_m, v_m_per_s
        return self.k_h * x_m + self.b_h * v_m_per_s

    # LinearMotor's external-force slot: subtracted too, so the intention enters with a minus here.
    def at(self, t_s: float) -> float:
        it = self.intention
        if isinstance(it, ExploratoryApproach) and it.exploring:
            x_int = it.position(t_s)
            f_h = self.k_h * (x_int - self._x) + self.b_h * (it.velocity(t_s) - self._v)
            if f_h >= self.feel_force_n or x_int >= self.explore_to_m:  # a wall felt, or explored far enough
                it.release(t_s, f_h >= self.feel_force_n)
        return -(self.k_h * it.position(t_s) + self.b_h * it.velocity(t_s))

    def approach(self) -> dict | None:
        """The exploratory approach's phase (ExploratoryApproach.phase), None without one."""
        it = self.intention
        return it.phase() if isinstance(it, ExploratoryApproach) else None

    def hand_force_n(self, t_s: float, x_m: float, v_m_per_s: float, a_m_per_s2: float) -> float:
        """F_h = k_h (x_int - x) + b_h (v_int - v) - m_h a: the force on the device, +x positive."""
        it = self.intention
        return (self.k_h * (it.position(t_s) - x_m) + self.b_h * (it.velocity(t_s) - v_m_per_s)
                - self.m_h * a_m_per_s2)

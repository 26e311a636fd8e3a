"""The operator's hand on the master device (master/operator.py) and the device as the master's
reference (master/device_reference.py)."""

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from common.params.motion import PlantParams, ReferenceParams
from common.params.bilateral import OperatorParams
from master.device_reference import DeviceReference
from master.operator_input import OperatorInputFilter
from master.operator import Operator, device_with_hand
from master.reference import make_reference
from drives.plant import LinearMotor

T = 1e-3
HAND = OperatorParams()
SINE = ReferenceParams()  # the paper's sine: 3 mm + 4 mm sin(pi t) + 3 mm sin(2.6 pi t + 1)


def _device(p: PlantParams, op: Operator, x0: float) -> LinearMotor:
    return LinearMotor(dataclasses.replace(device_with_hand(p, HAND), initial_position_m=x0), T, op, op)


def test_hand_mass_rides_on_the_device():
    p = PlantParams()
    assert device_with_hand(p, HAND).mass_kg == pytest.approx(p.mass_kg + HAND.hand_mass_kg)
    assert device_with_hand(p, HAND).force_constant_n_per_a == p.force_constant_n_per_a


def test_device_held_by_the_hand_matches_the_ode():
    """(m + m_h) x'' = K_t I - b x' + k_h (x_int - x) + b_h (v_int - v), no Coulomb friction, the
    intention the paper's sine and a constant current: the sub-stepped motor against an ODE solver."""
    p = dataclasses.replace(PlantParams(), coulomb_n=0.0, substeps=32)
    intention = make_reference(SINE)
    op = Operator(HAND, intention)
    dev = _device(p, op, 0.0)
    i = 0.2
    xs = []
    for k in range(2000):
        xs.append(dev.x)
        dev.step(i, k * T)
    m = p.mass_kg + HAND.hand_mass_kg

    def rhs(t, y):
        x, v = y
        f = (p.force_constant_n_per_a * i - p.viscous_n_s_per_m * v + HAND.hand_stiffness_n_per_m
             * (intention.position(t) - x) + HAND.hand_damping_n_s_per_m * (intention.velocity(t) - v))
        return [v, f / m]

    ref = solve_ivp(rhs, (0, 2.0), [0.0, 0.0], t_eval=np.arange(2000) * T, rtol=1e-10, atol=1e-13, max_step=1e-4)
    # explicit Euler in v over T / 32: 3.8 um at worst, in the first transient (an intention held over
    # each period instead of evaluated per sub-step: 19 um; a wrong sign: millimetres)
    assert np.max(np.abs(np.array(xs) - ref.y[0])) < 5e-6


def test_hand_force_is_the_spring_damper_less_the_hand_inertia():
    op = Operator(HAND, make_reference(SINE))
    t, x, v, a = 0.3, 0.004, 0.01, 0.5
    expected = (HAND.hand_stiffness_n_per_m * (op.intention.position(t) - x)
                + HAND.hand_damping_n_s_per_m * (op.intention.velocity(t) - v) - HAND.hand_mass_kg * a)
    assert op.hand_force_n(t, x, v, a) == pytest.approx(expected)
    # the two LinearMotor hooks add up to the spring-damper part
    assert -(op.force_n(x, v) + op.at(t)) == pytest.approx(expected + HAND.hand_mass_kg * a)


def test_a_held_device_rests_where_the_hand_wants_it():
    """Constant intention, no current: the device settles within F_c / k_h of it (Coulomb stiction)."""
    hold = ReferenceParams(kind="step", initial_m=0.004, final_m=0.004)
    op = Operator(HAND, make_reference(hold))
    dev = _device(PlantParams(), op, 0.0)
    for k in range(3000):
        dev.step(0.0, k * T)
    assert abs(dev.x - 0.004) <= PlantParams().coulomb_n / HAND.hand_stiffness_n_per_m + 1e-9
    assert dev.v == 0.0


def test_device_reference_position_velocity_and_feedforward():
    """A sampled smooth trajectory: x_r is the sample, v_r its backward difference, a_r the filtered
    second difference, and velocity(t + T) - velocity(t) = a_r T as MasterNode's feed-forward expects."""
    ref = DeviceReference(T, 500.0, 0.0)
    w = 2 * math.pi * 1.3
    for k in range(1000):
        t = k * T
        x = 0.003 * math.sin(w * t)
        ref.update(t, x)
    t = 999 * T
    assert ref.position(t) == 0.003 * math.sin(w * t)
    assert ref.velocity(t) == pytest.approx((0.003 * math.sin(w * t) - 0.003 * math.sin(w * (t - T))) / T)
    a_true = -0.003 * w * w * math.sin(w * (t - T))  # the second difference is centred one period back
    lag = 1.0 / 500.0  # first-order filter: a lag of 1 / g_a
    jerk = -0.003 * w**3 * math.cos(w * t)
    assert ref.acceleration_m_per_s2 == pytest.approx(a_true - lag * jerk, rel=0.02)
    assert (ref.velocity(t + T) - ref.velocity(t)) / T == pytest.approx(ref.acceleration_m_per_s2)


def _catch_up(anchor_m: float, device_m: list[float], wall_m: float) -> tuple[DeviceReference, list[float]]:
    """A re-join from ``anchor_m`` after a device at ``device_m[0]``, the device's readings ``device_m`` one a tick."""
    f = OperatorInputFilter(T, 0.1, 2.0, 0.05, -0.05, 0.05, anchor_m)
    ref = DeviceReference(T, 500.0, device_m[0], f)
    ref.update(0.0, device_m[0])
    ref.align(0.0, anchor_m)
    out = []
    for k, x in enumerate(device_m[1:], start=1):
        ref.update(k * T, x, 1, wall_m)
        out.append(ref.position(k * T))
    return ref, out


def test_a_rejoin_after_a_device_inside_the_reported_wall_waits_at_the_wall_until_the_device_comes_out():
    """The hand left the switched-off device 3 mm inside the wall the slave reported (6 mm); the slave rests at
    4 mm. The re-join carries the reference to the wall and no further while the device stays in; once the hand
    brings the device out to 5 mm the reference catches up with it, and is the device itself from then on."""
    inside, outside = [0.009] * 1500, [0.005] * 1500
    ref, x = _catch_up(0.004, inside + outside, 0.006)
    held = x[: len(inside) - 1]
    assert max(held) <= 0.006 + 1e-6 and held[-1] == pytest.approx(0.006, abs=1e-9)  # (the braking's discretisation)
    assert ref.held_ticks == len(inside) - 1
    assert x[-1] == 0.005 and ref.position(3000 * T) == 0.005  # caught up: the device itself
    unbounded, xu = _catch_up(0.004, inside + outside, math.inf)  # no wall reported: after the device, as before
    assert max(xu) == pytest.approx(0.009, abs=1e-9) and unbounded.held_ticks == 0


def test_a_rejoin_from_a_contact_holds_the_contact_and_pushes_no_further_in():
    """The slave rested pressing 0.5 mm past the reported wall; the device is 3 mm past it: the reference stays at
    the anchor (neither into the wall nor out of the contact) until the device comes back to it."""
    ref, x = _catch_up(0.0065, [0.009] * 500 + [0.006] * 1000, 0.006)
    assert x[:499] == [0.0065] * 499
    assert x[-1] == 0.006 and ref.held_ticks == 499


def test_a_rejoin_with_the_device_outside_the_wall_is_not_bounded():
    ref, x = _catch_up(0.004, [0.001] * 1000, 0.006)
    assert x[-1] == 0.001 and ref.held_ticks == 0


def test_a_catch_up_moving_in_brakes_for_the_wall_and_does_not_pass_it():
    """The device is 4 mm outside the wall when the re-join begins, and the hand moves it in at 50 mm/s: the target
    nearly has it, moving at its speed and more, when it crosses the wall; braking from there only once the goal
    stops at the wall took it 1.8 mm past (on the stiff wall: 16.5 N). The wall is the end of its range, braked for
    ahead: it comes to rest at the wall."""
    device = [0.002 + min(k * T * 0.05, 0.007) for k in range(2000)]
    ref, x = _catch_up(0.0, device, 0.006)
    assert max(x) <= 0.006 + 1e-6 and x[-1] == pytest.approx(0.006, abs=1e-9)
    assert ref.held_ticks > 0

"""Slave plant, environment and encoder against closed-form results."""

import math

import pytest

from common.params.environment import DisturbanceParams, EnvironmentParams
from common.params.motion import PlantParams
from drives.disturbance import ExternalForce
from common.velocity import BackwardDifference
from drives.encoder import Encoder
from drives.environment import HuntCrossleyWall, KelvinVoigtWall, NoEnvironment, make_environment
from drives.plant import LinearMotor

T = 1e-3


def motor(**kw):
    p = PlantParams(**kw)
    return LinearMotor(p, T, NoEnvironment(), ExternalForce(DisturbanceParams()))


def test_constant_current_no_friction_is_exact_parabola():
    m = motor(viscous_n_s_per_m=0.0, coulomb_n=0.0)
    for k in range(500):
        m.step(0.5, k * T)
    a = 21.0 * 0.5 / 0.55
    t = 0.5
    assert m.v == pytest.approx(a * t, rel=1e-12)
    assert m.x == pytest.approx(0.5 * a * t * t, rel=1e-12)


def test_viscous_coast_decays_exponentially():
    m = motor(coulomb_n=0.0, substeps=100)
    m.v = 0.1
    for k in range(200):
        m.step(0.0, k * T)
    tau = 0.55 / 3.0
    assert m.v == pytest.approx(0.1 * math.exp(-0.2 / tau), rel=1e-3)
    assert m.x == pytest.approx(0.1 * tau * (1 - math.exp(-0.2 / tau)), rel=1e-3)


def test_coulomb_friction_sticks_below_breakaway_and_stops_without_reversing():
    m = motor()
    m.step(0.5 / 21.0 * 0.99, 0.0)  # drive just under F_c
    assert m.v == 0.0 and m.x == 0.0
    m.v = 0.01
    for k in range(100):
        m.step(0.0, k * T)
    assert m.v == 0.0  # stopped, never negative
    stop_x = m.x
    m.step(0.0, 0.1)
    assert m.x == stop_x


def test_current_saturates_at_limit():
    m = motor()
    assert m.saturate(100.0) == 15.0 and m.saturate(-100.0) == -15.0 and m.saturate(1.0) == 1.0


def test_walls_push_only():
    p = EnvironmentParams(enabled=True, wall_position_m=0.006, stiffness_n_per_m=5000.0, damping_n_s_per_m=20.0)
    kv = KelvinVoigtWall(p)
    assert kv.force_n(0.005, 1.0) == 0.0
    assert kv.force_n(0.007, 0.0) == pytest.approx(5.0)
    assert kv.force_n(0.007, -1.0) == 0.0  # fast retreat: damping would pull, the wall does not
    hc = HuntCrossleyWall(p)
    assert hc.force_n(0.007, 0.0) == pytest.approx(5000.0 * 0.001**1.5)
    assert isinstance(make_environment(EnvironmentParams(enabled=False)), NoEnvironment)


def test_wall_equilibrium_under_constant_push():
    p = PlantParams(coulomb_n=0.0)
    env = KelvinVoigtWall(EnvironmentParams(enabled=True, wall_position_m=0.006))
    m = LinearMotor(p, T, env, ExternalForce(DisturbanceParams()))
    m.x = 0.006
    i = 1.0
    for k in range(5000):
        m.step(i, k * T)
    assert m.x == pytest.approx(0.006 + 21.0 * i / 5000.0, rel=1e-6)
    assert m.f_env == pytest.approx(21.0 * i, rel=1e-6)


def test_encoder_quantises_to_resolution_and_velocity_is_backward_difference():
    e = Encoder(1e-6)
    assert e.read(1.4e-6) == pytest.approx(1e-6)
    assert e.read(1.6e-6) == pytest.approx(2e-6)
    assert e.read(-1.6e-6) == pytest.approx(-2e-6)
    assert Encoder(0.0).read(1.234e-7) == 1.234e-7
    d = BackwardDifference(T, 0.0)
    assert d.update(2e-6) == pytest.approx(2e-3)
    assert d.update(2e-6) == 0.0


def test_disturbance_profiles():
    assert ExternalForce(DisturbanceParams(kind="step", force_n=2.0, start_s=1.0)).at(0.5) == 0.0
    assert ExternalForce(DisturbanceParams(kind="step", force_n=2.0, start_s=1.0)).at(1.5) == 2.0
    assert ExternalForce(DisturbanceParams(kind="ramp", rate_n_per_s=4.0, start_s=1.0)).at(1.5) == 2.0


def test_a_simulated_drive_is_made_of_its_parts_and_the_slave_motor_of_the_scenario():
    """SimulatedDrive takes the plant, the rate, the watchdog and its two loads (no scenario); slave_motor(s) is the
    slave's: the scenario's plant against its wall, whose scheduled changes fall on the first tick at or after
    their time; the watchdog W is the first tick at or after W."""
    import dataclasses

    from common.params.environment import WallChange
    from common.scenarios import load_scenario
    from drives.simulated import SimulatedDrive, slave_motor

    d = SimulatedDrive(PlantParams(coulomb_n=0.0), T, 0.0025, NoEnvironment(), ExternalForce(DisturbanceParams()))
    d.write(0.0, 1.0)
    assert d.read(3 * T).fault is None and d.read(4 * T).fault == "setpoint_timeout"  # W = 2.5 ms: 3 ticks
    s = load_scenario("paper-contact-sine")
    s = dataclasses.replace(s, environment=dataclasses.replace(
        s.environment, schedule=(WallChange(time_s=0.0105, parameter="wall_position_m", value=0.0),)))
    m = slave_motor(s)
    assert m.plant.m == s.plant.mass_kg and m.plant.kt == s.plant.force_constant_n_per_a and m.period_s == s.run.period_s
    assert isinstance(m.plant.env, KelvinVoigtWall) and m.plant.env.wall_m == s.environment.wall_position_m
    for k in range(11):
        m.write(k * T, 0.0)
    assert m.plant.env.wall_m == s.environment.wall_position_m  # due at 10.5 ms: tick 11, not yet
    m.write(11 * T, 0.0)
    assert m.plant.env.wall_m == 0.0

"""Force rendering on the master (master/feedback.py): the three modes, model updates that inject no
energy and no force steps, the passivity controller, and refusal of unusable models.

Passivity is a property of the rendered environment for any device motion, so most tests drive the
renderer with prescribed trajectories (open loop) and check the energy books from outside:
E = sum F[k] (x[k+1] - x[k]) (work done by the operator), V = k_r (x - x_r)_+^2 / 2 (stored).
"""

import dataclasses
import importlib.util
import math
from pathlib import Path

import numpy as np
import pytest

from common.params.bilateral import FeedbackParams
from master.feedback import FeedbackRenderer, device_current_a
from slave.environment_estimator import EnvironmentEstimate

T = 1e-3
MODEL = FeedbackParams(mode="model")


def model(seq, k=5000.0, c=20.0, xw=0.006, valid=True):
    return EnvironmentEstimate(seq, k, c, xw, 1.0, 0.1, 1e-6, 0.1, 100, valid, valid)


def _source_module():
    """master/feedback.py loaded from its source as a module of its own: a renderer class a test may
    subclass in the compiled build too (an interpreted class cannot subclass the compiled one)."""
    import master.feedback

    path = Path(master.feedback.__file__).with_name("feedback.py")  # (the compiled build: beside the extension)
    spec = importlib.util.spec_from_file_location("feedback_source", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


class Naive(_source_module().FeedbackRenderer):
    """Model-mediated rendering without the update rules: the received model at once."""

    def _update_model(self, x):
        if self._target is not None:
            self.have_model = True
            self.stiffness_n_per_m, self.damping_n_s_per_m, self.wall_position_m = self._target


def _books(r_cls, xs, models, p=MODEL):
    """Drive a renderer along xs, delivering models[k] (or None) before tick k. Returns F, E, V."""
    r = r_cls(p, T)
    n = len(xs)
    f, vst = np.zeros(n), np.zeros(n)
    prev = xs[0]
    for k, x in enumerate(xs):
        if models[k] is not None:
            r.receive_model(models[k])
        f[k] = r.step(x, (x - prev) / T)
        prev = x
        d = x - r.wall_position_m
        vst[k] = 0.5 * r.stiffness_n_per_m * d * d if r.have_model and d > 0 else 0.0
    e = np.concatenate(([0.0], np.cumsum(f[:-1] * np.diff(xs))))
    return f, e, vst


def test_none_renders_nothing_and_direct_renders_the_newest_force():
    none = FeedbackRenderer(FeedbackParams(mode="none"), T)
    none.receive_force(1, 5.0)
    none.receive_model(model(1))
    assert none.step(0.0065, 0.0) == 0.0
    d = FeedbackRenderer(FeedbackParams(mode="direct"), T)
    assert d.step(0.0, 0.0) == 0.0
    d.receive_force(5, 1.5)
    d.receive_force(3, 9.0)  # older: ignored
    d.receive_force(6, float("nan"))  # untrusted: ignored
    assert d.step(0.0, 0.0) == 1.5
    d.receive_force(7, 500.0)
    assert d.step(0.0, 0.0) == FeedbackParams().force_max_n  # clipped


def test_model_is_rendered_at_the_device_position_at_once():
    r = FeedbackRenderer(MODEL, T)
    assert r.step(0.0059, 0.0) == 0.0  # no model yet
    r.receive_model(model(1))
    assert r.step(0.0059, 0.0) == 0.0  # outside the wall
    # into the wall at 10 mm/s: F = k (x - x_w) + c x' at every tick, no delay in the loop. The first
    # tick inside also carries the passivity controller's damping: the penetration made under the held
    # zero force stored k dx^2 / 2 nobody paid for (0.25 uJ here); from then on the damper covers it.
    inside = 0
    for x in np.arange(0.00591, 0.0065, 1e-5):
        f = r.step(x, 0.01)
        if x <= 0.006:
            assert f == 0.0
            continue
        inside += 1
        expected = 5000 * (x - 0.006) + 20 * 0.01
        if inside == 1:
            assert expected < f < expected + 0.05
        else:
            assert f == pytest.approx(expected)
    assert r.passivity_damping_n_s_per_m == 0.0
    assert r.step(0.00649, -0.2) == 0.0  # pushes, never pulls


def test_a_first_model_arriving_with_the_device_inside_is_met_where_the_device_is():
    r = FeedbackRenderer(MODEL, T)
    r.step(0.0065, 0.0)
    r.receive_model(model(1))
    assert r.step(0.0065, 0.0) == 0.0  # no force step: the wall is put at the device
    assert r.step(0.0066, 0.0) == pytest.approx(5000 * 0.0001)  # stiffness felt for further penetration
    r.step(0.0059, 0.0)  # once out, the wall takes the received position
    assert r.wall_position_m == 0.006


def test_stiffening_while_pressed_waits_for_energy():
    """The device is held 0.5 mm inside a 5000 N/m wall; a 10000 N/m model arrives. Stiffening a
    compressed spring stores energy the operator did not put in: only what the rendered damper
    dissipated on the way in (the budget, here about 0.1 mJ) may pay for it; the rest waits until the
    device leaves the wall. A naive renderer jumps from 2.5 N to 5 N."""
    n = 700
    xs = np.concatenate((np.linspace(0.0055, 0.0065, 100), np.full(400, 0.0065), np.linspace(0.0065, 0.0055, 100),
                         np.linspace(0.0055, 0.0065, 100)))
    models = [None] * n
    models[0] = model(1)
    models[150] = model(2, k=10000.0)
    f, e, v = _books(FeedbackRenderer, xs, models)
    assert f[149] == pytest.approx(2.5, rel=1e-6)
    assert 2.5 < f[499] < 3.0
    assert f[699] == pytest.approx(5.0 + 20 * 0.01, rel=0.01)  # after leaving, the new wall in full
    fn, en, vn = _books(Naive, xs, models)
    assert fn[499] == pytest.approx(5.0, rel=1e-6)
    # naive: stiffening the compressed spring put 0.625 mJ into it that the operator never gave, and it
    # comes back out on the way out (less what the damper takes); ours stays passive
    assert (en - vn).min() < -0.4e-3
    assert (e - v).min() > -1e-6


def _random_case(seed, n=6000):
    rng = np.random.default_rng(seed)
    # smooth random device motion around the wall, 5.0-7.0 mm, up to about 40 mm/s
    knots = rng.uniform(0.005, 0.007, n // 200 + 2)
    xs = np.interp(np.arange(n), np.arange(knots.size) * 200, knots)
    xs = np.convolve(xs, np.ones(50) / 50, mode="same")
    xs[:50], xs[-50:] = xs[50], xs[-51]
    models = [None] * n
    for k in range(0, n, 20):
        models[k] = model(k + 1, k=float(np.exp(rng.uniform(np.log(1e3), np.log(5e4)))),
                          c=float(rng.uniform(0, 50)), xw=float(rng.uniform(0.0055, 0.0065)))
    return xs, models


@pytest.mark.parametrize("seed", range(5))
def test_random_models_inject_no_energy(seed):
    """Any motion, a model that jumps every 20 ms: the rendered environment never hands back more than
    the energy budget cap beyond what it received and stores (D = E - V never drops by more), and
    overall it is passive (E >= V, up to the sampling leak the passivity controller removes)."""
    xs, models = _random_case(seed)
    f, e, v = _books(FeedbackRenderer, xs, models)
    d = e - v
    leak = 0.5 * 5e4 * np.max(np.diff(xs)) ** 2  # k dx^2 / 2 of one held-force tick at the stiffest wall
    assert d.min() >= -3 * leak
    assert np.max(np.maximum.accumulate(d) - d) <= MODEL.energy_budget_max_j + 3 * leak
    fn, en, vn = _books(Naive, xs, models)
    assert (en - vn).min() < -10 * MODEL.energy_budget_max_j  # without the rules: far from passive


@pytest.mark.parametrize("seed", range(3))
def test_model_updates_cause_no_force_steps(seed):
    """The change a model update makes to the spring force k (x - x_w)_+ at the device's position is
    bounded per tick by the rates (the damper c x' engages with contact as on any wall; c itself moves
    at most damping_rate T per tick)."""
    xs, models = _random_case(seed)
    p = MODEL
    r = FeedbackRenderer(p, T)
    prev_x = xs[0]
    worst_spring, worst_c = 0.0, 0.0
    for k, x in enumerate(xs):
        if models[k] is not None:
            r.receive_model(models[k])
        before = (r.stiffness_n_per_m, r.damping_n_s_per_m, r.wall_position_m, r.have_model)
        r.step(x, (x - prev_x) / T)
        prev_x = x
        if not before[3]:
            continue
        spring = lambda kk, xw: kk * max(x - xw, 0.0)  # noqa: E731
        step = abs(spring(r.stiffness_n_per_m, r.wall_position_m) - spring(before[0], before[2]))
        pen = max(x - min(before[2], r.wall_position_m), 0.0)
        bound = (p.stiffness_rate_n_per_m_per_s * pen + max(before[0], r.stiffness_n_per_m) * p.wall_rate_m_per_s) * T
        worst_spring = max(worst_spring, step - bound)
        if x > min(before[2], r.wall_position_m):  # in contact with one of them: rate-limited
            worst_c = max(worst_c, abs(r.damping_n_s_per_m - before[1]) - p.damping_rate_n_s_per_m_per_s * T)
    assert worst_spring <= 1e-9 and worst_c <= 1e-9
    fn_steps = []
    rn = Naive(p, T)
    for k, x in enumerate(xs):
        if models[k] is not None:
            rn.receive_model(models[k])
        before = (rn.stiffness_n_per_m, rn.wall_position_m)
        rn.step(x, 0.0)
        fn_steps.append(abs(rn.stiffness_n_per_m * max(x - rn.wall_position_m, 0.0)
                            - before[0] * max(x - before[1], 0.0)))
    assert max(fn_steps) > 5.0  # the naive renderer steps by newtons


def test_passivity_controller_removes_the_sampling_leak():
    """A stiff undamped wall sampled at 1 kHz generates k dx^2 / 2 per tick (Colgate and Schenkel 1997);
    the passivity controller dissipates it, without it the rendered wall is active."""
    n = 2000
    t = np.arange(n) * T
    xs = 0.0065 + 0.0003 * np.sin(2 * np.pi * 15 * t)
    models = [None] * n
    models[0] = model(1, k=50000.0, c=0.0)
    out = {}
    for pc in (True, False):
        p = MODEL if pc else dataclasses.replace(MODEL, passivity_damping_max_n_s_per_m=0.0)
        f, e, v = _books(FeedbackRenderer, xs, models, p)
        out[pc] = (e - v).min()
    assert out[False] < -0.01  # 10 mJ generated in 2 s
    assert out[True] > -1e-4


def test_unusable_models_are_refused_and_limits_applied():
    r = FeedbackRenderer(MODEL, T)
    for bad in (model(1, k=float("nan")), model(2, k=-5.0), model(3, xw=float("inf")), model(4, valid=False)):
        r.receive_model(bad)
        r.step(0.0059, 0.0)
        assert not r.have_model
    r.receive_model(model(5, k=1e9, c=-3.0))
    r.step(0.0059, 0.0)
    assert r.stiffness_n_per_m == MODEL.stiffness_max_n_per_m and r.damping_n_s_per_m == 0.0
    r.receive_model(model(4, k=2000.0))  # older than the one in use: ignored
    r.step(0.0059, 0.0)
    assert r.stiffness_n_per_m == MODEL.stiffness_max_n_per_m


def test_device_current_pushes_back_and_saturates():
    assert device_current_a(2.0, 20.0, 15.0) == pytest.approx(-0.1)  # +F pushes toward -x
    assert device_current_a(1e4, 20.0, 15.0) == -15.0
    assert math.copysign(1.0, device_current_a(-1.0, 20.0, 15.0)) > 0


def test_a_softer_wall_that_moves_out_softens_though_the_move_waits_for_energy():
    """The combined step (softer, wall further out) adds stored energy and the budget cannot cover it: the stiffness
    and damping part, which releases energy, is taken alone; the wall's move waits."""
    r = FeedbackRenderer(MODEL, T)
    r.receive_model(model(1, k=20000.0, xw=0.0065))
    x = 0.0065
    r.step(x, 0.0)  # met where the device is
    for _ in range(50):  # pressed 0.1 mm in, at rest
        x = min(x + 2e-6, 0.0066)
        r.step(x, 0.0)
    r.receive_model(model(2, k=5000.0, xw=0.006))
    e0 = r.port_energy_j
    for _ in range(1000):
        r.step(x, 0.0)
    assert r.stiffness_n_per_m == 5000.0  # softened (at the stiffness rate, or slower where a halved step was taken)
    assert r.wall_position_m > 0.0063  # the wall has not moved out by much: no energy for it
    assert r.port_energy_j == e0
    assert r.updates_held > 0

"""Environment reaction force on the slave from the disturbance observer, its free-motion calibration,
and contact detection (issue 12, item 2; the reaction force observer of Murakami, Yu and Ohnishi 1993,
the paper's ref. [14]).

Force model. The true motor obeys m x'' = K_t I - b x' - F_c sgn(x') - F_env, and the DOB estimates
tau_dis = K_n I - a_n x'' (eq. 2), which by eq. (3) is

    tau_dis = (m - a_n) x'' + (K_n - K_t) I + b x' + F_c sgn(x') + F_env

so the environment force is the DOB's estimate minus the mass/force-constant mismatch and friction:

    F_env = tau_dis - [(m - a_n) x'' + (K_n - K_t) I + b x' + F_c s(x')] = K_t I - m x'' - b x' - F_c s(x')

Sampled, with the DOB's own signals at tick k (slave/dob.py): the mean acceleration over [k-2, k]
a[k] = (x[k] - 2 x[k-1] + x[k-2]) / T^2, the mean held current I_m[k] = (I[k-1] + I[k-2]) / 2, the
centred velocity v[k] = (x[k] - x[k-2]) / (2 T); all three describe the instant t_{k-1}. Then

    r[k]      = K_t I_m[k] - m a[k] - b v[k] - F_c s(v[k])
    F^[k]     = F^[k-1] + gamma (r[k] - F^[k-1]),     gamma = 2 g T / (2 - g T)      (the DOB's filter Q)

After a gap (the slave not run for some periods, the drive holding the last current meanwhile) the samples are
h_0 periods (x[k-1] to x[k]) and h_1 periods (x[k-2] to x[k-1]) apart, and the same construction holds over
the uneven span, as in the DOB (slave/dob.py): the divided difference is the span's time-weighted mean
acceleration, the current and the velocity its time-weighted means,

    a[k]      = 2 ((x[k] - x[k-1]) / h_0 - (x[k-1] - x[k-2]) / h_1) / ((h_0 + h_1) T^2)
    I_m[k]    = (h_0 I[k-1] + h_1 I[k-2]) / (h_0 + h_1),      v[k] = (x[k] - x[k-2]) / ((h_0 + h_1) T)
    F^[k]     = F^[k-1] + (1 - (1 - gamma)^h_0) (r[k] - F^[k-1])      (h_0 steps of the filter on r[k])

(the regressors' filters likewise), so that the estimate goes on under frequent short gaps instead of
waiting for two even periods. Where the current over the gap is not known (the drive switched itself off in
it), ``restart()``: the filters hold until two even periods have been seen.

With the DOB at the same cutoff and its known input the applied current (smc.injection = "inside_dob"),
F^ = tau^ - Q[(m - a_n) a + (K_n - K_t) I_m + b v + F_c s(v)] exactly: the DOB's estimate minus the
filtered model terms. s(v) = sat(v / v_eps) is the sign smoothed over v_eps (the encoder's velocity
is quantised; a bare sign would flip the estimate by 2 F_c at every count at low speed). Because Q is
linear, the regressors of the environment model are passed through the same Q: position_m = Q[x[k-1]],
velocity_m_per_s = Q[v[k]], so that F^ and (position_m, velocity_m_per_s) describe the same instant
(slave/environment_estimator.py relies on this; without it the lag of F^, about T + 1/g, would read
as a damping error of k times that lag).

Calibration (FreeMotionCalibration). In free motion F_env = 0, so K_t I = m x'' + b x' + F_c s(x'):
homogeneous in (K_t, m, b, F_c), so free motion alone fixes the parameters only up to a common scale
(the force scale of a sensorless estimate). Two ways to fix it:
  - a second free-motion run with a known payload p added to the moving mass:
        p x'' = K_t I - m x'' - b x' - F_c s(x')      (rows of both runs; p = 0 in the first)
    is solved for theta = [K_t, m, b, F_c] by least squares;
  - one run, K_t taken as given (datasheet or nominal): K_t I = m x'' + b x' + F_c s(x'), theta = [m, b, F_c];
    a wrong K_t scales F^, and so the identified stiffness, by K_t,true / K_t,given.
All signals are first passed through the same two-pole low-pass (filter_cutoff_rad_s, a shared LTI
filter keeps the equation): the second difference of a 1 um encoder has about 0.7 m/s^2 of
quantisation noise per sample, which in a regressor would bias m toward zero (errors in variables).
Samples with |v| < min_speed_m_per_s (stiction at reversals, where F_c s(v) is not the friction) and
the first settle_s of each run (filter start) are left out.

Cutoff. The regressors go through the same Q as the force, so the cutoff g trades noise against
detection lag only, not against bias: the default 200 rad/s (the DOB's is 500) lags 1/g = 5 ms and
passes about a third of the encoder-quantisation noise that 500 rad/s would (docs/bilateral.md).

Contact detection (ContactDetector): in contact from the tick F^ has stayed above force_on_n for
on_ticks consecutive ticks, out of contact from the tick it has stayed below force_off_n for off_ticks.
force_off_n < force_on_n is the hysteresis (no chatter while F^ hovers near one threshold); the
durations reject short spikes (noise, friction transients at reversals: at rest Coulomb friction is
anywhere in +-F_c and F^ can read up to F_c). Defaults 0.6 N on, 0.3 N off, 5 ms each. Detection
lags the true onset by the time F_env takes to reach force_on_n, plus the filter's lag, plus on_ticks.

The paper's identifiers (section VI.B) ride along unchanged as features: the model-following error
x_vir - x_enc and the SMC current u_smc. The SMC carries what the DOB has not yet caught, the residual
of eq. (9), delta tau = F_env s / (s + g_d) ~ F'_env / g_d, so K_n u_smc (low-passed) is the *rate*
of the contact force divided by g_d, and e_mf, which drives it, follows the rate too: they identify
changes of the contact force, not the force, which F^ gives directly; F^ does not use them
(tests/sim/test_force_estimate.py checks the relation).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
import numpy as np

from common.messages import Record

from common.params.bilateral import CalibrationParams, EstimatorParams
from common.params.ticks import seconds_to_ticks


@dataclass(frozen=True)
class ForceModel:
    """The motor as the force estimate sees it: F_env = K_t I - m x'' - b x' - F_c s(x')."""

    mass_kg: float
    force_constant_n_per_a: float
    viscous_n_s_per_m: float
    coulomb_n: float
    residual_rms_n: float = 0.0  # calibration fit residual (filtered units), 0 when given
    samples: int = 0  # calibration samples used, 0 when given


def smooth_sign(v: float, eps: float) -> float:
    r = v / eps
    return 1.0 if r > 1.0 else (-1.0 if r < -1.0 else r)


class ContactDetector:
    __slots__ = ("on_n", "off_n", "on_ticks", "off_ticks", "in_contact", "onset", "_count")

    def __init__(self, force_on_n: float, force_off_n: float, on_ticks: int, off_ticks: int):
        if not force_off_n < force_on_n:
            raise ValueError("force_off_n must be below force_on_n")
        self.on_n, self.off_n = force_on_n, force_off_n
        self.on_ticks, self.off_ticks = max(1, on_ticks), max(1, off_ticks)
        self.in_contact = False
        self.onset = False  # True on the tick contact was declared
        self._count = 0

    def step(self, force_n: float, periods: int = 1) -> bool:
        """``periods``: since the previous step (> 1 after a gap: the force taken as held over it)."""
        self.onset = False
        if not self.in_contact:
            self._count = self._count + periods if force_n > self.on_n else 0
            if self._count >= self.on_ticks:
                self.in_contact, self.onset, self._count = True, True, 0
        else:
            self._count = self._count + periods if force_n < self.off_n else 0
            if self._count >= self.off_ticks:
                self.in_contact, self._count = False, 0
        return self.in_contact


class ForceEstimate(Record):
    """One tick of the reaction-force observer; position/velocity are aligned with force_n. A value class as
    the messages are (common/messages.py Record: fields, equality, unpacking), native in the compiled build,
    where a named tuple would be built by interpreted code at every step."""

    _fields = ("force_n", "position_m", "velocity_m_per_s", "in_contact", "contact_onset", "model_following_error_m",
               "smc_current_a")

    def __init__(self, force_n: float, position_m: float, velocity_m_per_s: float, in_contact: bool,
                 contact_onset: bool, model_following_error_m: float, smc_current_a: float):
        self.force_n = force_n  # F^, pushes the slave toward -x (the sign of f_env)
        self.position_m = position_m  # Q[x[k-1]]
        self.velocity_m_per_s = velocity_m_per_s  # Q[v[k]]
        self.in_contact = in_contact
        self.contact_onset = contact_onset
        self.model_following_error_m = model_following_error_m  # feature: x_vir - x_enc
        self.smc_current_a = smc_current_a  # feature: u_smc


class ReactionForceObserver:
    """Per tick, after the slave has chosen its current: ``step(x_enc[k], I[k], e_mf[k], u_smc[k])``.

    I[k] is the current applied over [k, k+1) (the one the DOB records); F^[k] uses I[k-1], I[k-2].
    After ticks not run (a stalled process) ``step(..., periods=n)``: the differences over the uneven span
    (the module docstring). Where the current over a gap is not known (the drive switched itself off in
    it) ``restart()``: the next two ticks' differences would use a current that was not applied, so the
    filters hold (F^, position, velocity keep their values) until the history is whole again.
    """

    __slots__ = ("kt", "m", "b", "fc", "v_eps", "gamma", "_inv_t", "_inv_t2", "_half_inv_t", "_x1", "_x2", "_i1",
                 "_i2", "_h1", "_n", "_skip", "force_n", "position_m", "velocity_m_per_s", "contact")

    def __init__(self, model: ForceModel, cutoff_rad_s: float, period_s: float, initial_position_m: float,
                 coulomb_smoothing_m_per_s: float, contact: ContactDetector):
        gt = cutoff_rad_s * period_s
        if gt > 2.0 / 3.0:
            raise ValueError(f"cutoff {cutoff_rad_s} rad/s too high for T = {period_s} s (g T <= 2/3)")
        self.kt, self.m = model.force_constant_n_per_a, model.mass_kg
        self.b, self.fc = model.viscous_n_s_per_m, model.coulomb_n
        self.v_eps = coulomb_smoothing_m_per_s
        self.gamma = 2.0 * gt / (2.0 - gt)
        self._inv_t = 1.0 / period_s
        self._inv_t2 = 1.0 / (period_s * period_s)
        self._half_inv_t = 0.5 / period_s
        self._x1 = self._x2 = initial_position_m
        self._i1 = self._i2 = 0.0
        self._h1 = 1  # periods from x[k-2] to x[k-1]
        self._n = 0
        self._skip = 0
        self.force_n = 0.0
        self.position_m = initial_position_m
        self.velocity_m_per_s = 0.0
        self.contact = contact

    @classmethod
    def from_params(cls, model: ForceModel, p: EstimatorParams, period_s: float,
                    initial_position_m: float) -> "ReactionForceObserver":
        det = ContactDetector(p.contact_force_on_n, p.contact_force_off_n, seconds_to_ticks(p.contact_on_s, period_s),
                              seconds_to_ticks(p.contact_off_s, period_s))
        return cls(model, p.force_cutoff_rad_s, period_s, initial_position_m, p.coulomb_smoothing_m_per_s, det)

    def restart(self) -> None:
        if self._n >= 2:
            self._skip = 2

    def step(self, position_encoder_m: float, current_a: float, model_following_error_m: float = 0.0,
             smc_current_a: float = 0.0, periods: int = 1) -> ForceEstimate:
        """``periods``: since the previous step (> 1 after a gap, the drive holding the current recorded last)."""
        x = position_encoder_m
        h0, h1 = periods, self._h1
        if self._skip:
            self._skip -= 1
        elif self._n >= 2:
            if h0 == 1 and h1 == 1:
                acc = (x - 2.0 * self._x1 + self._x2) * self._inv_t2
                v = (x - self._x2) * self._half_inv_t
                f_i = self.kt * 0.5 * (self._i1 + self._i2)
                g = self.gamma
            else:
                span = float(h0 + h1)
                acc = 2.0 * ((x - self._x1) / h0 - (self._x1 - self._x2) / h1) / span * self._inv_t2
                v = (x - self._x2) / span * self._inv_t
                f_i = self.kt * (h0 * self._i1 + h1 * self._i2) / span
                g = 1.0 - (1.0 - self.gamma) ** h0
            r = f_i - self.m * acc - self.b * v - self.fc * smooth_sign(v, self.v_eps)
            self.force_n += g * (r - self.force_n)
            self.position_m += g * (self._x1 - self.position_m)
            self.velocity_m_per_s += g * (v - self.velocity_m_per_s)
        else:
            self._n += 1
            self.position_m = x
        self._x2, self._x1 = self._x1, x
        self._i2, self._i1 = self._i1, current_a
        self._h1 = h0
        c = self.contact
        in_contact = c.step(self.force_n, h0)
        return ForceEstimate(self.force_n, self.position_m, self.velocity_m_per_s, in_contact, c.onset,
                             model_following_error_m, smc_current_a)


class _LowPass2:
    """Two cascaded first-order sections y += a (u - y), a = 1 - exp(-w T) (critically damped)."""

    __slots__ = ("a", "y1", "y2")

    def __init__(self, a: float, y0: float = 0.0):
        self.a, self.y1, self.y2 = a, y0, y0

    def step(self, u: float) -> float:
        self.y1 += self.a * (u - self.y1)
        self.y2 += self.a * (self.y1 - self.y2)
        return self.y2


class _Run:
    """State of one free-motion run: the last two positions and currents, the four filters."""

    __slots__ = ("payload_kg", "x1", "x2", "i1", "i2", "n", "f_current", "f_accel", "f_vel", "f_sign")

    def __init__(self, payload_kg: float, x0: float, a: float):
        self.payload_kg = payload_kg
        self.x1 = self.x2 = x0
        self.i1 = self.i2 = 0.0
        self.n = 0
        self.f_current, self.f_accel, self.f_vel, self.f_sign = (_LowPass2(a) for _ in range(4))


class FreeMotionCalibration:
    """Least squares on free-motion runs: ``start_run(payload_kg, x0)``, then ``step(x_enc, I)`` per tick
    (the same order as :class:`ReactionForceObserver`), then ``solve()``."""

    def __init__(self, period_s: float, filter_cutoff_rad_s: float, min_speed_m_per_s: float, settle_s: float,
                 coulomb_smoothing_m_per_s: float):
        self.period_s = period_s
        self._a = 1.0 - math.exp(-filter_cutoff_rad_s * period_s)
        self.min_speed = min_speed_m_per_s
        self.settle_ticks = seconds_to_ticks(settle_s, period_s)
        self.v_eps = coulomb_smoothing_m_per_s
        self._ata = np.zeros((4, 4))  # normal equations of y = phi . [K_t, m, b, F_c]
        self._aty = np.zeros(4)
        self._yty = 0.0
        self.samples = 0
        self.payload_samples = 0
        self._run: _Run | None = None

    @classmethod
    def from_params(cls, p: CalibrationParams, period_s: float, coulomb_smoothing_m_per_s: float):
        return cls(period_s, p.filter_cutoff_rad_s, p.min_speed_m_per_s, p.settle_s, coulomb_smoothing_m_per_s)

    def start_run(self, payload_kg: float, initial_position_m: float) -> None:
        self._run = _Run(payload_kg, initial_position_m, self._a)

    def step(self, position_encoder_m: float, current_a: float) -> None:
        r = self._run
        if r is None:
            raise RuntimeError("start_run() first")
        x = position_encoder_m
        T = self.period_s
        if r.n >= 2:
            acc = (x - 2.0 * r.x1 + r.x2) / (T * T)
            v = (x - r.x2) / (2.0 * T)
            i_f = r.f_current.step(0.5 * (r.i1 + r.i2))
            a_f = r.f_accel.step(acc)
            v_f = r.f_vel.step(v)
            s_f = r.f_sign.step(smooth_sign(v, self.v_eps))
            if r.n >= self.settle_ticks and abs(v_f) >= self.min_speed:
                phi = np.array([i_f, -a_f, -v_f, -s_f])
                y = r.payload_kg * a_f
                self._ata += np.outer(phi, phi)
                self._aty += phi * y
                self._yty += y * y
                self.samples += 1
                if r.payload_kg != 0.0:
                    self.payload_samples += 1
        r.n += 1
        r.x2, r.x1 = r.x1, x
        r.i2, r.i1 = r.i1, current_a

    def solve(self, force_constant_n_per_a: float | None = None) -> ForceModel:
        """All four parameters (needs a payload run), or m, b, F_c with K_t given."""
        if force_constant_n_per_a is None:
            if self.payload_samples < 100 or self.samples - self.payload_samples < 100:
                raise ValueError("identifying K_t needs a run with and a run without a payload "
                                 f"(samples: {self.samples - self.payload_samples} without, {self.payload_samples} with)")
            theta = np.linalg.solve(self._ata, self._aty)
            ss = self._yty - 2.0 * theta @ self._aty + theta @ self._ata @ theta
        else:
            if self.samples < 100:
                raise ValueError(f"too few moving samples ({self.samples})")
            # y' = y - K_t i_f = phi[1:] . [m, b, F_c]
            kt = force_constant_n_per_a
            a, b = self._ata, self._aty
            ata = a[1:, 1:]
            aty = b[1:] - kt * a[1:, 0]
            sub = np.linalg.solve(ata, aty)
            theta = np.concatenate(([kt], sub))
            ss = self._yty - 2.0 * theta @ b + theta @ a @ theta
        kt, m, bv, fc = (float(t) for t in theta)
        rms = math.sqrt(max(ss, 0.0) / self.samples)
        return ForceModel(m, kt, bv, fc, rms, self.samples)

"""Online estimate of the wall the slave touches: position, stiffness, damping, with an uncertainty
(issue 12, item 3).

Model (Kelvin-Voigt, for x > x_w):  F = k (x - x_w) + c x', linear in [k, c, k x_w]. Written about a
reference x_r (the position of the first contact sample, fixed afterwards) and with scaled regressors
so that the three parameters are forces of similar size (the covariance stays well conditioned):

    y = F^,   phi = [(x - x_r) / s_x,  x' / s_v,  1],   theta = [k s_x,  c s_v,  k (x_r - x_w)]
    k = theta_0 / s_x,   c = theta_1 / s_v,   x_w = x_r - s_x theta_2 / theta_0

(F^, x, x' are the reaction-force observer's aligned outputs, common/force_estimate.py.)

Samples used: in contact, F^ >= the contact release threshold (the linear model holds only there; out
of contact there is nothing to learn and the estimate is held), |x'| >= min_speed (near a velocity
reversal the slave sticks and Coulomb friction is anywhere in +-F_c, which the force model cannot
know; on the paper's contact sine, using those samples biases k by +2.5 % and c by +7 %), and at least
boundary_ticks = 4 / (g T) ticks (the observer filter's settling, 20 ticks at 200 rad/s) away from
either end of the contact: the filter commutes with the model only where the model is linear, and
across the contact boundaries the force is clipped (F = 0 outside the wall, and on a fast retreat
k (x - x_w) + c x' < 0 while still inside), so samples within the filter's memory of a boundary mix
the clipped force in. Samples wait boundary_ticks in a queue and are dropped if the contact ends
before they are used (on a 22 800 N/m, 50 N s/m wall the retreat tail alone read as a changed wall).

Recursive least squares with exponential forgetting lambda (memory about 1 / (1 - lambda) samples):

    e     = y - phi' theta                        (a-priori error)
    g     = P phi / (lambda_k + phi' P phi)
    theta = theta + g e
    P     = (P - g phi' P) / lambda_k

Covariance safeguards (estimator wind-up, Astrom and Wittenmark, "Adaptive Control"):
  - bounded covariance: lambda_k = lambda unless forgetting would make trace(P) exceed trace(P_0);
    then lambda_k = 1 for that sample. While the slave slides along one direction only, forgetting would
    inflate P without bound in the unexcited ones and the first new sample would throw theta anywhere;
    here P stays below P_0 and forgetting resumes by itself when excitation returns.
  - covariance resetting on a detected change: once min_samples samples have been used since the
    last restart, a short-memory mean of the a-priori error, m = b m + (1 - b) e with b = 1 - 1 /
    change_samples, is compared with change_threshold x max(sigma, noise_floor); beyond it the wall no
    longer is the one estimated, and P restarts at P_0 (theta kept as the starting point, the sample
    count restarted so the estimate is marked not valid until min_samples new samples). Forgetting
    alone would mix old and new walls for about 1 / (1 - lambda) = 500 samples, a few contacts.
  - free-space correction: a sample out of contact with F^ < the release threshold at a position
    where the model predicts, inside its wall, k (x - x_w) + c x' > the contact threshold contradicts
    the model (the wall moved away, or was placed too far out): theta_2 is lowered so that the model
    predicts the release threshold there (the wall moves just past the slave) and P_22 grows by P_0
    (the offset is uncertain again, what is known of k and c stays). Without it a wall that retreats
    is never found: the master keeps rendering the old one, the operator stops there, and the slave,
    following the operator, never reaches the new wall. Not from samples with |x'| below the observer's
    Coulomb smoothing speed (coulomb_smoothing_m_per_s): there the slave sticks, the friction it meets is
    anywhere in +-F_c and F^ may read up to F_c below the wall's force. A slave at rest inside a soft,
    damped wall (a reversal 0.7 mm deep in 1000 N/m, 80 N s/m: 0.69 N of wall force read as 0.21 N) would
    otherwise move the wall estimate 0.4 mm past the true one.

Uncertainty. The residual variance sigma^2 is the forgetting-weighted mean of e^2 / (1 + phi' P phi /
lambda_k); for white residuals, weighted least squares with weights lambda^(n-i) gives
Cov(theta) = sigma^2 P / (1 + lambda). Standard deviations: of k and c from the diagonal, of x_w by the
delta method with grad x_w = [s_x theta_2 / theta_0^2, 0, -s_x / theta_0]. The observer's noise is
coloured (quantised second difference through a first-order filter), so they are indicative only.
Valid: at least min_samples samples since the last restart and k > 0. Converged: valid,
std(k) / k <= converged_stiffness_rel_std and std(x_w) <= converged_wall_std_m.

Hunt-Crossley contact, F = k delta^n + c delta^n x' (n > 1, delta = x - x_w): the linear model is then
wrong, and least squares converges to the best line through the samples it sees. For samples near a
penetration delta_0 this is the tangent: k_eff = n k delta_0^(n-1), c_eff = c delta_0^n, and a wall
x_w,eff = x_w + delta_0 (1 - 1/n) inside the true one (the tangent of a convex curve crosses zero past
its root); over a range of penetrations, the least-squares secant of that range. The estimate thus
depends on how hard the slave pushes, sigma grows with the curvature, and the change detector may
restart when the operating range moves (tests/sim/test_environment_estimator.py measures the tangent case).
"""

from __future__ import annotations

import math
from collections import deque
from common.messages import EnvironmentEstimate  # noqa: F401 (the model's message content, defined there)
from common.params.bilateral import EstimatorParams


def _identity(p0: float) -> list[list[float]]:
    return [[p0, 0.0, 0.0], [0.0, p0, 0.0], [0.0, 0.0, p0]]


class EnvironmentEstimator:
    """``step(F^, x, x', in_contact)`` once per slave tick; ``estimate(seq)`` whenever the model is sent."""

    def __init__(self, p: EstimatorParams, period_s: float):
        self.lam = p.forgetting_factor
        self.boundary_ticks = max(1, int(math.ceil(4.0 / (p.force_cutoff_rad_s * period_s))))
        self.p0 = p.initial_covariance
        self.trace_max = 3.0 * p.initial_covariance
        self.sx, self.sv = p.position_scale_m, p.velocity_scale_m_per_s
        self.min_force = p.contact_force_off_n
        self.contact_force = p.contact_force_on_n
        self.min_speed = p.min_speed_m_per_s
        self.stick_speed = p.coulomb_smoothing_m_per_s
        self.min_samples = p.min_samples
        self.tol_k, self.tol_x = p.converged_stiffness_rel_std, p.converged_wall_std_m
        self.change_threshold = p.change_threshold
        self.beta = 1.0 - 1.0 / p.change_samples
        self.noise_floor = p.noise_floor_n
        self.P = _identity(self.p0)
        self.theta = [0.0, 0.0, 0.0]
        self.x_ref: float | None = None
        self.samples = 0  # used since the last restart
        self.resets = 0
        self.free_space_corrections = 0
        self.mean_error_n = 0.0
        self.last_error_n = 0.0
        self._s2 = 0.0  # forgetting-weighted sum of normalised e^2
        self._w = 0.0  # and of the weights
        self._tick = 0
        self._contact_ticks = 0
        self._pending: deque[tuple[int, float, float, float]] = deque()

    def _restart(self) -> None:
        self.P = _identity(self.p0)
        self.samples = 0
        self._s2 = self._w = 0.0
        self.mean_error_n = 0.0
        self.resets += 1

    def step(self, force_n: float, position_m: float, velocity_m_per_s: float, in_contact: bool) -> bool:
        """One tick's aligned sample; returns whether a sample was used this tick (the one of
        boundary_ticks ago)."""
        self._tick += 1
        if not in_contact:
            self._pending.clear()  # the last boundary_ticks of a contact are within the filter's reach of its end
            self._contact_ticks = 0
            if self.x_ref is not None:
                self._free_space(force_n, position_m, velocity_m_per_s)
            return False
        self._contact_ticks += 1
        if (self._contact_ticks > self.boundary_ticks and force_n >= self.min_force
                and abs(velocity_m_per_s) >= self.min_speed):
            self._pending.append((self._tick, force_n, position_m, velocity_m_per_s))
        pending = self._pending
        if pending and self._tick - pending[0][0] >= self.boundary_ticks:
            _, f, x, v = pending.popleft()
            self._update(f, x, v)
            return True
        return False

    def _update(self, force_n: float, position_m: float, velocity_m_per_s: float) -> None:
        if self.x_ref is None:
            self.x_ref = position_m
        phi = ((position_m - self.x_ref) / self.sx, velocity_m_per_s / self.sv, 1.0)
        th = self.theta
        e = force_n - (phi[0] * th[0] + phi[1] * th[1] + phi[2] * th[2])
        if self.samples >= self.min_samples:
            self.mean_error_n = self.beta * self.mean_error_n + (1.0 - self.beta) * e
            if abs(self.mean_error_n) > self.change_threshold * max(self.residual_std_n, self.noise_floor):
                self._restart()
        P = self.P
        pp = [P[i][0] * phi[0] + P[i][1] * phi[1] + P[i][2] * phi[2] for i in range(3)]
        s1 = phi[0] * pp[0] + phi[1] * pp[1] + phi[2] * pp[2]
        lam = self.lam
        trace = P[0][0] + P[1][1] + P[2][2]
        if (trace - (pp[0] * pp[0] + pp[1] * pp[1] + pp[2] * pp[2]) / (lam + s1)) / lam > self.trace_max:
            lam = 1.0  # forgetting would wind the covariance up: suspended for this sample
        g = [v / (lam + s1) for v in pp]
        for i in range(3):
            th[i] += g[i] * e
        inv = 1.0 / lam
        for i in range(3):
            for j in range(i, 3):
                P[i][j] = P[j][i] = (P[i][j] - g[i] * pp[j]) * inv
        self._s2 = self.lam * self._s2 + e * e / (1.0 + s1 / lam)
        self._w = self.lam * self._w + 1.0
        self.samples += 1
        self.last_error_n = e

    def _free_space(self, force_n: float, x: float, v: float) -> None:
        """The slave is free at x where the model predicts contact: the wall is not there."""
        th, x_ref = self.theta, self.x_ref
        if x_ref is None or self.samples < self.min_samples or th[0] <= 0.0 or force_n >= self.min_force \
                or abs(v) < self.stick_speed:
            return
        static = th[0] * (x - x_ref) / self.sx + th[2]  # k (x - x_w)
        if static <= 0.0:
            return  # outside the wall as estimated: nothing to contradict
        predicted = static + th[1] * v / self.sv
        if predicted > self.contact_force:
            th[2] -= predicted - self.min_force
            self.P[2][2] += self.p0
            self.free_space_corrections += 1

    # ------------------------------------------------------------------ read-out

    @property
    def residual_std_n(self) -> float:
        return math.sqrt(self._s2 / self._w) if self._w > 0.0 else float("nan")

    def estimate(self, seq: int) -> EnvironmentEstimate:
        th, P = self.theta, self.P
        sigma = self.residual_std_n
        if self.x_ref is None or th[0] <= 0.0 or not self._w > 0.0:
            nan = float("nan")
            return EnvironmentEstimate(seq, nan, nan, nan, nan, nan, nan, sigma, self.samples, False, False)
        k = th[0] / self.sx
        c = th[1] / self.sv
        xw = self.x_ref - self.sx * th[2] / th[0]
        s2 = sigma * sigma / (1.0 + self.lam)
        std_k = math.sqrt(max(s2 * P[0][0], 0.0)) / self.sx
        std_c = math.sqrt(max(s2 * P[1][1], 0.0)) / self.sv
        g0 = self.sx * th[2] / (th[0] * th[0])
        g2 = -self.sx / th[0]
        std_x = math.sqrt(max(s2 * (g0 * g0 * P[0][0] + 2.0 * g0 * g2 * P[0][2] + g2 * g2 * P[2][2]), 0.0))
        valid = self.samples >= self.min_samples
        converged = bool(valid and std_k <= self.tol_k * k and std_x <= self.tol_x)
        return EnvironmentEstimate(seq, k, c, xw, std_k, std_c, std_x, sigma, self.samples, valid, converged)

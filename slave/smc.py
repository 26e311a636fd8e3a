"""Discrete-time sliding-mode controller that makes the real slave follow the virtual slave (eq. 14-20).

    xi = [dx, dv] = [x_vir - x_act, v_vir - v_act]                    (14)
    sigma = G xi = alpha dx + beta dv,     G B = beta K_n / a_n        (15), B = [0, K_n / a_n]^T

form = "paper" (eq. 19-20 as printed):
    u[k] = u[k-1] + (a_n / (beta K_n)) (lambda sigma[k] + mu sgn sigma[k])

form = "equivalent" (keeps the equivalent-control estimate u_eq[k] = u[k-1] + (GB)^-1 sigma'[k]):
    u[k] = u[k-1] + (a_n / (beta K_n)) (sigma'[k] + lambda sigma[k] + mu sgn sigma[k]),
    sigma'[k] = (sigma[k] - sigma[k-1]) / T

The printed form sums sigma only: with the SMC current seen by the DOB, the error obeys roughly
dx''' = -(lambda / T)(alpha dx + beta dx') / beta, with no s^2 term, which Routh-Hurwitz rules out
(docs/paper-notes.md, finding 2). The equivalent form adds the proportional (GB)^-1 sigma / T path that damps it.
u is clamped to +-current_limit_a (anti-windup); when the total current is bounded below what u asks
(a saturation, a hold's bound) u continues from the part applied (back-calculation).

Samples missed (the controller not run for n - 1 periods, the drive holding the current): the sigma'
terms of the recursion telescope, sum_j gain sigma'[j] T / T = gain (sigma[k] - sigma[k0]) / T, so they are
the controller's proportional part P = gain sigma / T in incremental form. After a gap the step takes the whole
increment (lambda and mu act once: they sum over the samples present). Dropping it instead would leave u biased
by gain (sigma[k-n] - sigma[k]) / T, which only the lambda term removes (time constant 1 / lambda), while the
axis runs away from the virtual slave.

P is deadbeat for a current held one period: on the nominal plant it removes sigma's error in one sample. The
drive holds it until the next sample, m periods later, so the error left is about (1 - m) times what it was:
m = 2 is marginal and longer holds grow it (an overshoot that ends at the speed or current monitor when gaps
keep coming). So P is scaled by the hold expected next, h: the recent mean sample interval in periods,

    h[k] = 1 + (1 - w) (h[k-1] - 1) + w (n[k] - 1),         P[k] = gain sigma[k] / (h[k] T),
    u[k] = u[k-1] + gain ((sigma[k] / h[k] - sigma[k-1] / h[k-1]) / T + lambda sigma[k] + mu sgn sigma[k]),

with w = HOLD_WEIGHT a sample. The error left after a hold of m is then about (1 - m / h): damped for every
hold below 2 h. On time (n = 1 throughout) h = 1 exactly and the law is the equivalent form above, bit for
bit; after a gap h - 1 decays until 1 + (h - 1) rounds to 1 (about 350 samples), and the law is that again.
Only after :meth:`reset` (torque off, a fresh hold) is the first increment not taken (a bumpless start), and
h starts at 1 on it, whatever gap came before.
"""

from __future__ import annotations

from typing import Final

HOLD_WEIGHT: Final = 0.1  # w: weight of a sample's interval in the expected hold h


class SlidingModeController:
    __slots__ = ("alpha", "beta", "lam", "mu", "gain", "inv_t", "equivalent", "limit", "u", "sigma", "_fresh",
                 "hold_periods", "_p_prev")

    def __init__(self, alpha: float, beta: float, lam: float, mu: float, form: str, mass_kg: float,
                 force_constant_n_per_a: float, period_s: float, current_limit_a: float):
        if form not in ("paper", "equivalent"):
            raise ValueError(f"unknown SMC form {form!r}")
        self.alpha, self.beta, self.lam, self.mu = alpha, beta, lam, mu
        self.gain = mass_kg / (beta * force_constant_n_per_a)  # (G B)^-1
        self.inv_t = 1.0 / period_s
        self.equivalent = form == "equivalent"
        self.limit = current_limit_a
        self.u = 0.0
        self.sigma = 0.0
        self._fresh = False
        self.hold_periods = 1.0  # h: the hold expected for this sample's current, in periods
        self._p_prev = 0.0  # sigma[k-1] / h[k-1]

    def reset(self) -> None:
        """Torque off or a fresh hold: no stored current, no derivative history."""
        self.u = 0.0
        self.sigma = 0.0
        self._fresh = True
        self.hold_periods = 1.0
        self._p_prev = 0.0

    def back_calculate(self, u_applied: float) -> float:
        """The current applied was bounded below the controller's output (a hold's bound, saturation):
        the recursion continues from the part actually applied (back-calculation anti-windup)."""
        lim = self.limit
        self.u = lim if u_applied > lim else (-lim if u_applied < -lim else u_applied)
        return self.u

    def step(self, dx_m: float, dv_m_per_s: float, periods: int = 1) -> float:
        """One sample, ``periods`` periods after the previous one (1 on time)."""
        sigma = self.alpha * dx_m + self.beta * dv_m_per_s
        sgn = 1.0 if sigma > 0.0 else (-1.0 if sigma < 0.0 else 0.0)
        drive = self.lam * sigma + self.mu * sgn
        if self.equivalent:
            if self._fresh:  # the first sample after a reset: no increment, h = 1 (the gap before it is forgotten)
                self._fresh = False
                self._p_prev = sigma
            else:
                h = self.hold_periods
                if periods != 1 or h != 1.0:  # on time the update gives h = 1 anyway: skipped, the 1 kHz path
                    h = 1.0 + (h - 1.0) * (1.0 - HOLD_WEIGHT) + (periods - 1) * HOLD_WEIGHT
                    self.hold_periods = h
                p = sigma if h == 1.0 else sigma / h
                drive += (p - self._p_prev) * self.inv_t
                self._p_prev = p
        u = self.u + self.gain * drive
        lim = self.limit
        u = lim if u > lim else (-lim if u < -lim else u)
        self.sigma = sigma
        self.u = u
        return u

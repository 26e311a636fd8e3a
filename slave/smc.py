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
the controller's proportional part in incremental form. After a gap the step takes the whole increment,

    u[k] = u[k-n] + (a_n / (beta K_n)) ((sigma[k] - sigma[k-n]) / T + lambda sigma[k] + mu sgn sigma[k]),

which keeps that part equal to gain sigma[k] / T, as if no sample had been missed (lambda and mu act once:
they sum over the samples present). Dropping the increment instead would leave u biased by
gain (sigma[k-n] - sigma[k]) / T, which only the lambda term removes (u's error decays by (1 - lambda T)
a sample: time constant T / (lambda T) = 1 / lambda s), while the axis runs away from the virtual slave.
Only after :meth:`reset` (torque off, a fresh hold) is the first increment not taken: a bumpless start.
"""

from __future__ import annotations


class SlidingModeController:
    __slots__ = ("alpha", "beta", "lam", "mu", "gain", "inv_t", "equivalent", "limit", "u", "sigma", "_sigma_prev",
                 "_fresh")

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
        self._sigma_prev = 0.0
        self._fresh = False

    def reset(self) -> None:
        """Torque off or a fresh hold: no stored current, no derivative history."""
        self.u = 0.0
        self.sigma = 0.0
        self._sigma_prev = 0.0
        self._fresh = True

    def back_calculate(self, u_applied: float) -> float:
        """The current applied was bounded below the controller's output (a hold's bound, saturation):
        the recursion continues from the part actually applied (back-calculation anti-windup)."""
        lim = self.limit
        self.u = lim if u_applied > lim else (-lim if u_applied < -lim else u_applied)
        return self.u

    def step(self, dx_m: float, dv_m_per_s: float) -> float:
        sigma = self.alpha * dx_m + self.beta * dv_m_per_s
        sgn = 1.0 if sigma > 0.0 else (-1.0 if sigma < 0.0 else 0.0)
        drive = self.lam * sigma + self.mu * sgn
        if self.equivalent:
            if self._fresh:
                self._fresh = False
            else:
                drive += (sigma - self._sigma_prev) * self.inv_t
        u = self.u + self.gain * drive
        lim = self.limit
        u = lim if u > lim else (-lim if u < -lim else u)
        self._sigma_prev = sigma
        self.sigma = sigma
        self.u = u
        return u

"""Disturbance observer of the slave (Fig. 1, eq. 4 and 9), in sampled form.

Continuous form: tau^_dis = g_d / (s + g_d) tau_dis with tau_dis = K_n i - a_n q'' (eq. 2), so the
residual delta tau = tau_dis - tau^_dis = tau_dis s / (s + g_d) (eq. 9): a ramp of rate r leaves
r / g_d, and a step F leaves a velocity error F / (a_n g_d) (eq. 5) once compensated.

Sampled form, at tick k with the encoder position x[k] and the currents I[j] held over [j, j+1):

    d[k]      = K_n (I[k-1] + I[k-2]) / 2 - a_n (x[k] - 2 x[k-1] + x[k-2]) / T^2
    tau^[k]   = tau^[k-1] + gamma (d[k] - tau^[k-1])
    gamma     = 2 g_d T / (2 - g_d T)

Under a zero-order hold the second difference of x is exactly the mean of the last two held
accelerations, so d[k] is the disturbance averaged over [k-2, k] (centred one period back) and is
zero for a nominal plant. The estimate is applied over [k, k+1), half a period after k. gamma is the
one first-order gain for which the whole sampled loop (one period of measurement lag, half a period
of hold, the filter's (1 - gamma) / gamma) has the continuous observer's DC lag 1 / g_d, which makes
eq. (9) hold in steady state: residual T (1/2 + 1/gamma) r = r / g_d. It needs g_d T <= 2/3.

After a gap (the controller not run for some periods, the drive holding the last current meanwhile) the
samples are h_0 periods (x[k-1] to x[k]) and h_1 periods (x[k-2] to x[k-1]) apart, and the same
construction holds over the uneven span: under a zero-order hold the divided difference is the span's
time-weighted mean acceleration, and the current its time-weighted mean,

    d[k]      = K_n (h_0 I[k-1] + h_1 I[k-2]) / (h_0 + h_1)
                - a_n 2 ((x[k] - x[k-1]) / h_0 - (x[k-1] - x[k-2]) / h_1) / ((h_0 + h_1) T^2)
    tau^[k]   = tau^[k-1] + (1 - (1 - gamma)^h_0) (d[k] - tau^[k-1])      (h_0 steps of the filter on d[k])

(h_0 = h_1 = 1: the even form above), so that the estimate goes on under frequent short gaps instead of
waiting for two even periods. Where the current over the gap is not known (the drive switched itself
off in it: its setpoint watchdog), :meth:`reset` drops the estimate: it starts again from 0 once two new
periods have been seen (a disturbance of before the gap, a contact the axis has since left, is not
pushed against).
"""

from __future__ import annotations


class DisturbanceObserver:
    __slots__ = ("a_n", "k_n", "gamma", "_inv_t2", "_x1", "_x2", "_i1", "_i2", "_h1", "_n", "estimate_n")

    def __init__(self, mass_kg: float, force_constant_n_per_a: float, cutoff_rad_s: float, period_s: float,
                 initial_position_m: float = 0.0):
        gt = cutoff_rad_s * period_s
        if gt > 2.0 / 3.0:
            raise ValueError(f"DOB cutoff {cutoff_rad_s} rad/s too high for T = {period_s} s (g_d T <= 2/3)")
        self.a_n = mass_kg
        self.k_n = force_constant_n_per_a
        self.gamma = 2.0 * gt / (2.0 - gt)
        self._inv_t2 = 1.0 / (period_s * period_s)
        self._x1 = self._x2 = initial_position_m
        self._i1 = self._i2 = 0.0
        self._h1 = 1  # periods from x[k-2] to x[k-1]
        self._n = 0
        self.estimate_n = 0.0

    def prime(self, x_m: float) -> None:
        """The first sample, before any estimate: the positions before it are taken to be the same."""
        self._x1 = self._x2 = x_m

    def reset(self) -> None:
        """The current over the last gap is not known (the drive switched itself off): no estimate, until
        two new periods have been seen."""
        self._n = 0
        self.estimate_n = 0.0

    def estimate(self, x_m: float, periods: int = 1) -> float:
        """tau^[k] from the new position x[k], ``periods`` after the previous one (> 1: a gap, the drive
        holding the current recorded last); call once per tick before :meth:`record_current`."""
        h0, h1 = periods, self._h1
        if self._n >= 2:
            if h0 == 1 and h1 == 1:
                d = 0.5 * self.k_n * (self._i1 + self._i2) - self.a_n * (x_m - 2.0 * self._x1 + self._x2) * self._inv_t2
                self.estimate_n += self.gamma * (d - self.estimate_n)
            else:
                span = float(h0 + h1)
                a = 2.0 * ((x_m - self._x1) / h0 - (self._x1 - self._x2) / h1) / span * self._inv_t2
                d = self.k_n * (h0 * self._i1 + h1 * self._i2) / span - self.a_n * a
                self.estimate_n += (1.0 - (1.0 - self.gamma) ** h0) * (d - self.estimate_n)
        else:
            self._n += 1
        self._x2 = self._x1
        self._x1 = x_m
        self._h1 = h0
        return self.estimate_n

    def record_current(self, current_a: float) -> None:
        """The current the observer takes as known input over [k, k+1)."""
        self._i2 = self._i1
        self._i1 = current_a

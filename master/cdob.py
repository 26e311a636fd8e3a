"""Communication disturbance observer on the master (Fig. 3, eq. 6-8), optionally without the round trip's lag.
(``cdob.enabled = false``: none, x^ = q_d, q'^ = q'_d, the delayed PD it answers for.)

    tau_nw(t)   = K_n i_c(t) - a_n q''_s(t - D_m)                              (6)
    dq'_s(t)    = (1 / a_n) int G tau_nw,   G = g_c / (s + g_c)                 (7)
    q'^_s(t)    = q'_s(t - D_m) + dq'_s(t)                                      (8)

G commutes with the integral, and (1 / a_n) int K_n i_c is the master's nominal model velocity
q'_n (common.nominal), so (7) is dq'_s = G (q'_n - q'_s(t - D_m)): the CDOB blends the nominal model
(below g_c) with the delayed measurement q_d = q_s(t - D_m) (above g_c),

    printed:   q^_s = G q_n + (1 - G) q_d = q_n + (1 - G)(q_d - q_n)

the position being the same construction one integral up (the "modified CDOB" that also predicts
position), the velocity the same with q'_n, q'_d. Computed in this integrated form the estimate needs no
differentiation of the quantised, delayed velocity, and a missing or repeated slave sample cannot
accumulate into a drift. A disturbance that moves the slave off its nominal response is lumped into tau_nw
and removed with the delay: at low frequency q'^_s = q'_n, blind to it (eq. 13). G is discretised by
backward Euler, y[k] = y[k-1] + (g_c T / (1 + g_c T)) (u[k] - y[k-1]), which keeps the continuous DC lag
1 / g_c.

Lag compensation (``cdob.lag_compensation``). q_d - q_n holds, besides the slave's departure from the
model, the round trip's own lag q_n(c) - q_n(t), c the master tick of the command the slave played when it
was measured (the state's ``command_seq``); its fast part passes (1 - G) and reaches the PD as a tracking
error. With the model's history the departure is taken against the model at c instead:

    compensated:   q^_s = q_n + (1 - G)(q_d - q_n[c]),   q'^_s = q'_n + (1 - G)(q'_d - q'_n[c])

and the printed form is the special case q_n[c] := q_n(t). The two differ by (1 - G)(q_n(t) - q_n[c]),
whatever the slave does, so both stay blind to a slow departure (eq. 13). The history is a ring of
``history_ticks`` entries indexed by command seq, written once a tick (``record``); a state is paired
with q_n[c] once, when it arrives (``pair``), so a held state (a lost or late one) keeps its pairing.
A state whose c is not in the ring (before the first command, c = -1; older than the ring, after a
long stall; one the ring never held, from another master) is paired with the model of its arrival tick,
that state's estimate is then the printed one.

Gate. The model's history predicts the slave only while the slave follows the model. With
r = q_n[c] (q_n of now for an unpaired state) the estimate is the printed one plus a share w of the lag:

    q^_s = q_n + (1 - G)(q_d - q_n) + w (1 - G)(q_n - r)      (w = 1: the compensated form above)

w from the departure's envelope E[k] = max(|q_d - r|, E[k-1] exp(-T / tau_r)) (a paired state's |q_d - r|,
held over its repeats; an unpaired one only lets E decay): w = 1 for E <= e_full, 0 for E >= e_zero, linear
between. So a slave that leaves its model (a stage unlike it on a stiff wall, a stall) gets the printed
CDOB within a tick of its departure's arrival, and the lag compensation back tau_r ln(E / e_full) after.
"""

from __future__ import annotations

import math


class CommunicationDisturbanceObserver:
    __slots__ = ("gamma", "_dx", "_dv", "position_m", "velocity_m_per_s", "lag_compensation", "_n", "_seq",
                 "_hx", "_hv", "_ref_x", "_ref_v", "_paired", "paired_seq", "_lx", "_lv", "_gate_on", "_gate_off",
                 "_decay", "departure_envelope_m", "weight", "_ux", "_uv", "_live", "enabled")

    def __init__(self, cutoff_rad_s: float, period_s: float, lag_compensation: bool = False,
                 history_ticks: int = 1, gate_full_m: float = math.inf, gate_zero_m: float = math.inf,
                 gate_release_s: float = 1.0, enabled: bool = True):
        """``enabled=False``: no observer, the estimate is the delayed state itself (the delayed PD's)."""
        if history_ticks < 1:
            raise ValueError(f"history_ticks must be >= 1, got {history_ticks}")
        if not 0.0 < gate_full_m <= gate_zero_m:
            raise ValueError(f"need 0 < gate_full_m <= gate_zero_m, got {gate_full_m}, {gate_zero_m}")
        if not gate_release_s > 0.0:
            raise ValueError(f"gate_release_s must be > 0, got {gate_release_s}")
        gt = cutoff_rad_s * period_s
        self.gamma = gt / (1.0 + gt)
        self._dx = 0.0  # G (q_n - q_d): the printed position correction
        self._dv = 0.0  # G (q'_n - q'_d): dq'_s of eq. (7)
        self._lx = 0.0  # G (q_n - r): the lag's slow part, r = q_n[c] (q_n when unpaired)
        self._lv = 0.0
        self._ux = 0.0  # u = q_n - r, the lag filter's input (held while unpaired)
        self._uv = 0.0
        self._live = False  # the lag filter runs on a paired state (else it was started on this one)
        self.position_m = 0.0
        self.velocity_m_per_s = 0.0
        self.lag_compensation = lag_compensation
        n = history_ticks if lag_compensation else 1
        self._n = n
        self._seq = [-1] * n  # command seq held in each slot (-1: none)
        self._hx = [0.0] * n  # q_n[seq]
        self._hv = [0.0] * n  # q'_n[seq] (the mean velocity the CDOB compares)
        self._ref_x = 0.0  # q_n[c] of the state in use
        self._ref_v = 0.0
        self._paired = False  # the state in use was found in the history
        self.paired_seq = -1  # its c, or -1 when paired with the arrival tick's model
        self._gate_on = gate_full_m
        self._gate_off = gate_zero_m
        self._decay = math.exp(-period_s / gate_release_s)
        self.departure_envelope_m = 0.0  # E: peak |q_d - q_n[c]|, released with gate_release_s
        self.weight = 1.0 if lag_compensation else 0.0  # w: the share of the lag taken out
        self.enabled = enabled
    def record(self, seq: int, model_x: float, model_v: float) -> None:
        """The model state sent with command ``seq`` (lag compensation only; otherwise a no-op)."""
        if not self.lag_compensation or seq < 0:
            return
        i = seq % self._n
        self._seq[i] = seq
        self._hx[i] = model_x
        self._hv[i] = model_v

    def forget(self) -> None:
        """The model was set to a new state (an anchor): its history no longer describes it."""
        for i in range(self._n):
            self._seq[i] = -1

    def pair(self, command_seq: int) -> bool:
        """A new slave state arrived, measured under command ``command_seq``: take q_n at that command
        for it. Returns whether the history held it (else the state pairs with the current model)."""
        self._paired = False
        self.paired_seq = -1
        if not self.lag_compensation or command_seq < 0:
            return False
        i = command_seq % self._n
        if self._seq[i] != command_seq:
            return False
        self._ref_x = self._hx[i]
        self._ref_v = self._hv[i]
        self._paired = True
        self.paired_seq = command_seq
        return True

    def update(self, model_x: float, model_v: float, delayed_x: float, delayed_v: float) -> tuple[float, float]:
        if not self.enabled:  # x^ = q_d: the PD closed on the delayed measurement
            self.position_m, self.velocity_m_per_s = delayed_x, delayed_v
            return delayed_x, delayed_v
        g = self.gamma
        self._dx += g * (model_x - delayed_x - self._dx)
        self._dv += g * (model_v - delayed_v - self._dv)
        x = delayed_x + self._dx
        v = delayed_v + self._dv
        if self.lag_compensation:  # + w (1 - G)(q_n - r)
            e = self.departure_envelope_m * self._decay
            if self._paired:
                rx = self._ref_x
                dep = abs(delayed_x - rx)
                if dep > e:
                    e = dep
                self._ux = model_x - rx
                self._uv = model_v - self._ref_v
                if not self._live:  # bumpless: (1 - G) u starts at 0, as if u had stood still before
                    self._live = True
                    self._lx = self._ux
                    self._lv = self._uv
            else:
                self._live = False
            self.departure_envelope_m = e
            self._lx += g * (self._ux - self._lx)
            self._lv += g * (self._uv - self._lv)
            lo, hi = self._gate_on, self._gate_off
            w = 1.0 if e <= lo else (0.0 if e >= hi else (hi - e) / (hi - lo))
            self.weight = w
            x += w * (self._ux - self._lx)
            v += w * (self._uv - self._lv)
        self.position_m = x
        self.velocity_m_per_s = v
        return x, v

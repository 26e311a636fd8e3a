"""Force rendered to the operator on the master device (issue 12, item 4). Sign: F > 0 pushes the device
toward -x, the sign of the slave's environment force f_env.

    none:    F = 0
    direct:  F(t) = F^_s(t - D_b), the slave's force estimate as it arrives (newest by sequence number;
             0 once no new one has come for direct_timeout_s: a lost backward link does not hold a force),
             direct force reflection, the classical baseline; with the round trip D_f + D_b the loop
             device -> slave -> wall -> device is a delayed spring, active for every k_env > 0
             (Lawrence 1993, "Stability and transparency in bilateral teleoperation").
    model:   model-mediated teleoperation (Mitra and Niemeyer 2008, "Model-mediated telemanipulation",
             IJRR 27(2)): the latest environment model received from the slave is rendered at the
             device's own, current position, with no delay in the loop,
                 F = max(0, k_r (x - x_r) + c_r x')  for x > x_r,   else 0,
             and p_r = (k_r, c_r, x_r) follows the received model p_m under three rules:

    R-1 provisional wall (provisional_wall): before any model has been received, once the
       slave's states have reported F^ >= provisional_force_n for provisional_onset_s, the target is
       p_m = (provisional_stiffness, provisional_damping, x_s), x_s the slave's position in the first of
       those states, and R0-R2 apply to it as to a model; the first model received replaces it (by R1/R2).
       A state that contradicts it (the slave past x_s, moving in, with F^ < provisional_force_n / 2) drops
       it: the force falls to 0 (the energy it stored is not handed back: passive). It renders a first
       contact no sooner than D_b + provisional_onset_s after the slave touched, and cannot undo a
       penetration the device reached before that (docs/bilateral.md, Limitations).
    R0 first model: p_r = p_m, but the wall no closer than the device (x_r = max(x_m, x)): a model
       that arrives with the device already past its wall is met where the device is (no force step).
       The same after a tick whose force was not applied (the device switched off: ``suppress()``; ticks
       not run: ``gap()``): a device that went past the rendered wall meanwhile meets it where it is.
    R1 free space: if the device is outside both the rendered and the received wall (x <= x_r and
       x <= x_m), p_r = p_m at once: zero force before and after, no energy moves.
    R2 in contact: p_r moves toward p_m by at most (stiffness_rate, damping_rate, wall_rate) x T per
       tick (no force steps), except that a wall that would pass through a device lying outside the
       rendered wall first moves onto the device for free (x_r = x). A step whose stored-energy change
           dV = V(p_r'; x) - V(p_r; x),   V(p; x) = k (x - x_w)_+^2 / 2
       is positive is taken only if the energy budget B covers it (B -= dV), else halved up to four
       times, else only its stiffness and damping part if B covers that (a softer wall whose wall
       moves out is not held back by the move), else held until the device leaves the wall; a
       negative dV (softer, or a wall moving away) is energy the update took out of the spring,
       added to B.

Energy bookkeeping: the passivity observer of Hannaford and Ryu 2002 ("Time-domain passivity control
of haptic interfaces") and Ryu, Kwon and Hannaford 2004 ("Stable teleoperation with time-domain
passivity control", the paper's ref. [2]), on the one-port "rendered environment". After each tick
the work the operator did on it, W = F[k-1] (x[k] - x[k-1]) (exact for the held force), is added to
the port energy E, and the budget grows by what the rendered environment dissipated over the tick,
B += W - (V(p; x[k]) - V(p; x[k-1])); B is capped at energy_budget_max_j (an energy tank in the sense
of Franken et al. 2011, "Bilateral telemanipulation with time delays: a two-layer approach combining
passivity and transparency"). Without the cap B = E - V, so the rendered environment is passive,
E >= V >= 0; with it, D = E - V never drops by more than energy_budget_max_j over any interval: no
model update can hand the operator more than that beyond what it received and still stores. B < 0
means the sampled rendering itself was active (a force held over a tick while the spring compresses
generates k dx^2 / 2, Colgate and Schenkel 1997, "Passivity of a class of sampled-data systems": it
takes b > k T / 2 of damping); then the passivity controller adds the damping
alpha = min(-B / (T x'^2), passivity_damping_max) for the tick, which dissipates the deficit if the
device keeps its velocity. Model parameters that are not finite or not valid are refused (network
input is untrusted), k and c are clamped to their maxima, the force to +-force_max_n.
"""

from __future__ import annotations

import math
from enum import IntEnum

from common.params.bilateral import FeedbackParams
from common.messages import EnvironmentEstimate
from common.params.ticks import seconds_to_ticks


class FeedbackMode(IntEnum):
    """``feedback.mode``, resolved once when the renderer is made (not a string compared every tick)."""

    NONE = 0
    DIRECT = 1
    MODEL = 2

    @property
    def label(self) -> str:
        """The name in ``[feedback]`` and in summaries: ``none``, ``direct``, ``model``."""
        return self.name.lower()

    @classmethod
    def parse(cls, label: str) -> FeedbackMode:
        """The mode named ``label`` in ``[feedback]``; ValueError naming it if there is none."""
        for mode in cls:
            if mode.label == label:
                return mode
        raise ValueError(f"feedback.mode {label!r}: must be one of {', '.join(m.label for m in cls)}")


def device_current_a(force_n: float, force_constant_n_per_a: float, current_limit_a: float) -> float:
    """The master device current that renders ``force_n`` (pushing toward -x): sat(-F / K_t)."""
    i = -force_n / force_constant_n_per_a
    return current_limit_a if i > current_limit_a else (-current_limit_a if i < -current_limit_a else i)


def _clamp(v: float, lo: float, hi: float) -> float:
    return lo if v < lo else (hi if v > hi else v)


def _toward(v: float, target: float, step: float) -> float:
    d = target - v
    return target if abs(d) <= step else v + (step if d > 0 else -step)


def _energy(k: float, xw: float, x: float) -> float:
    d = x - xw
    return 0.5 * k * d * d if d > 0.0 else 0.0


class FeedbackRenderer:
    """``receive_force(seq, F)`` / ``receive_model(estimate)`` as messages arrive, ``step(x, x')`` per
    master tick with the device's encoder position and velocity; returns the force to render."""

    def __init__(self, p: FeedbackParams, period_s: float):
        self.mode = FeedbackMode.parse(p.mode)
        self.T = period_s
        self.p = p
        self._force_seq = -1
        self._delayed_force_n = 0.0
        self._force_age = 0  # ticks since the newest force estimate came
        self._stale_ticks = max(1, seconds_to_ticks(p.direct_timeout_s, period_s))
        self._model_seq = -1
        self._target: tuple[float, float, float] | None = None  # (k, c, x_w) received
        self.have_model = False
        self.stiffness_n_per_m = 0.0  # rendered p_r
        self.damping_n_s_per_m = 0.0
        self.wall_position_m = math.inf
        self.budget_j = 0.0
        self.port_energy_j = 0.0
        self.passivity_damping_n_s_per_m = 0.0
        self.force_n = 0.0
        self.updates_held = 0  # ticks an energy-increasing update was deferred
        self._unapplied = False  # the last tick's force was not applied (the drive disabled, or ticks not run)
        self._x_prev: float | None = None
        # the provisional wall: the first contact as the slave's states report it, until a model arrives
        self._onset_ticks = max(0, seconds_to_ticks(p.provisional_onset_s, period_s))
        self._models_received = 0
        self._onset_seq = -1  # first state of the current run at or above provisional_force_n
        self._onset_position_m = math.nan
        self.provisional = False  # the target is the provisional wall
        self.provisional_walls = 0  # provisional walls set
        self.provisional_dropped = 0  # and dropped, contradicted by the slave's states

    # -------------------------------------------------------------- messages

    def new_sender(self) -> None:
        """A restarted slave (a new epoch: its ticks count from 0 again): accept its messages from the
        start of its sequence; the rendered model stays until the new slave's first model arrives."""
        self._force_seq = -1
        self._model_seq = -1

    def receive_force(self, seq: int, force_n: float, position_m: float = math.nan,
                      velocity_m_per_s: float = math.nan) -> None:
        """A slave state's force estimate F^ (and the slave's position and velocity at that tick)."""
        if seq > self._force_seq and math.isfinite(force_n):
            self._force_seq = seq
            self._delayed_force_n = force_n
            self._force_age = 0
            if (self.mode == FeedbackMode.MODEL and self.p.provisional_wall and self._models_received == 0
                    and math.isfinite(position_m) and math.isfinite(velocity_m_per_s)):
                self._first_contact(seq, force_n, position_m, velocity_m_per_s)

    def _first_contact(self, seq: int, f: float, x: float, v: float) -> None:
        """R-1: before any model, the slave's reported contact becomes a provisional wall; one it contradicts
        (pushing in past the wall with less than half the onset force) is dropped."""
        p = self.p
        if self.provisional:
            tgt = self._target
            if tgt is not None and x > tgt[2] and v > 0.0 and f < 0.5 * p.provisional_force_n:
                self._drop_provisional()
            return
        if f < p.provisional_force_n:
            self._onset_seq = -1
            return
        if self._onset_seq < 0:
            self._onset_seq, self._onset_position_m = seq, x
        if seq - self._onset_seq >= self._onset_ticks:
            self._target = (min(p.provisional_stiffness_n_per_m, p.stiffness_max_n_per_m),
                            min(p.provisional_damping_n_s_per_m, p.damping_max_n_s_per_m), self._onset_position_m)
            self.provisional = True
            self.provisional_walls += 1

    def _drop_provisional(self) -> None:
        """No wall where the provisional one is: rendered no more (the force falls to 0, which takes no energy
        from the port's budget; what the spring stored is not handed back)."""
        self._target = None
        self.provisional = False
        self.provisional_dropped += 1
        self._onset_seq = -1
        if self.have_model and self._x_prev is not None:  # what the spring stored is dissipated, not returned
            v = _energy(self.stiffness_n_per_m, self.wall_position_m, self._x_prev)
            self.budget_j = min(self.budget_j + v, self.p.energy_budget_max_j)
        self.have_model = False
        self.stiffness_n_per_m = self.damping_n_s_per_m = 0.0
        self.wall_position_m = math.inf

    def receive_model(self, m: EnvironmentEstimate) -> None:
        if m.seq <= self._model_seq or not m.valid:
            return
        k, c, xw = m.stiffness_n_per_m, m.damping_n_s_per_m, m.wall_position_m
        if not (math.isfinite(k) and math.isfinite(c) and math.isfinite(xw)) or k <= 0.0:
            return
        p = self.p
        self._model_seq = m.seq
        self._models_received += 1
        self.provisional = False
        self._target = (min(k, p.stiffness_max_n_per_m), _clamp(c, 0.0, p.damping_max_n_s_per_m), xw)

    def received_wall_m(self) -> float:
        """The wall of the environment model received (or of the provisional wall), inf before any."""
        tgt = self._target
        return tgt[2] if tgt is not None else math.inf

    # -------------------------------------------------------------- tick

    def step(self, x_m: float, v_m_per_s: float) -> float:
        if self._x_prev is not None:
            self._observe(x_m, self._x_prev)
        self._x_prev = x_m
        if self._unapplied:  # nothing was rendered meanwhile: a wall the device went past is met where it is (R0)
            self._unapplied = False
            if self.have_model and x_m > self.wall_position_m:
                self.wall_position_m = x_m
        mode = self.mode
        if mode == FeedbackMode.NONE:
            f = 0.0
        elif mode == FeedbackMode.DIRECT:
            self._force_age += 1
            f = self._delayed_force_n if self._force_age <= self._stale_ticks else 0.0
        else:
            self._update_model(x_m)
            f = self._render(x_m, v_m_per_s)
        fmax = self.p.force_max_n
        self.force_n = _clamp(f, -fmax, fmax)
        return self.force_n

    def suppress(self) -> None:
        """The device did not apply this tick's force (its drive disabled): the passivity observer counts
        the tick with the force it really had, 0."""
        self.force_n = 0.0
        self.passivity_damping_n_s_per_m = 0.0
        self._unapplied = True

    def gap(self) -> None:
        """Ticks not run before this one in which the device's drive switched itself off (a device master stalled
        past the drive's setpoint watchdog): treated as a tick not applied."""
        self._unapplied = True

    def _observe(self, x: float, x_prev: float) -> None:
        """Passivity observer over the tick that just ended, from x_prev to x (parameters were constant over it);
        over a tick whose force was not applied the spring's energy is not charged to the budget (no force
        stored it, and the wall is met where the device is on the next tick)."""
        dx = x - x_prev
        w = self.force_n * dx
        self.port_energy_j += w
        if self.have_model and not self._unapplied:
            k, xw = self.stiffness_n_per_m, self.wall_position_m
            dv = _energy(k, xw, x) - _energy(k, xw, x_prev)
            self.budget_j = min(self.budget_j + w - dv, self.p.energy_budget_max_j)

    def _update_model(self, x: float) -> None:
        tgt = self._target
        if tgt is None:
            return
        kt, ct, xt = tgt
        if not self.have_model:
            self.have_model = True
            self.stiffness_n_per_m, self.damping_n_s_per_m = kt, ct
            self.wall_position_m = max(xt, x)  # met where the device is: V = 0
            return
        k, c, xw = self.stiffness_n_per_m, self.damping_n_s_per_m, self.wall_position_m
        if x <= xw and x <= xt:  # R1
            self.stiffness_n_per_m, self.damping_n_s_per_m, self.wall_position_m = kt, ct, xt
            return
        if x <= xw and xt < x:  # the wall passes through the device: it first lands on it, for free
            xw = x
        p, T = self.p, self.T
        k1 = _toward(k, kt, p.stiffness_rate_n_per_m_per_s * T)
        c1 = _toward(c, ct, p.damping_rate_n_s_per_m_per_s * T)
        x1 = _toward(xw, xt, p.wall_rate_m_per_s * T)
        v0 = _energy(k, xw, x)
        s = 1.0
        for _halving in range(5):
            kk, cc, xx = k + s * (k1 - k), c + s * (c1 - c), xw + s * (x1 - xw)
            dv = _energy(kk, xx, x) - v0
            if dv <= 0.0 or dv <= self.budget_j:
                self.budget_j = min(self.budget_j - dv, p.energy_budget_max_j)
                self.stiffness_n_per_m, self.damping_n_s_per_m, self.wall_position_m = kk, cc, xx
                return
            s *= 0.5
        self.updates_held += 1
        # energy-increasing part deferred; the free move of the wall onto the device still stands, and so does a
        # step of stiffness and damping alone that the budget covers (a softer wall is not held back by its move)
        dv = _energy(k1, xw, x) - v0
        if dv <= 0.0 or dv <= self.budget_j:
            self.budget_j = min(self.budget_j - dv, p.energy_budget_max_j)
            self.stiffness_n_per_m, self.damping_n_s_per_m = k1, c1
        self.wall_position_m = xw

    def _render(self, x: float, v: float) -> float:
        f = 0.0
        if self.have_model:
            d = x - self.wall_position_m
            if d > 0.0:
                f = self.stiffness_n_per_m * d + self.damping_n_s_per_m * v
                if f < 0.0:
                    f = 0.0
        alpha = 0.0
        if self.budget_j < 0.0 and v != 0.0:
            alpha = min(-self.budget_j / (self.T * v * v), self.p.passivity_damping_max_n_s_per_m)
        self.passivity_damping_n_s_per_m = alpha
        return f + alpha * v

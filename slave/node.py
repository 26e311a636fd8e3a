"""The slave side, one tick at a time (Fig. 5): simulated motor, encoder, DOB, virtual slave, SMC.

At local tick k (time t_k = k T), with the commands that arrived since the last tick:

    x_enc[k]  = encoder(x[k]);  v[k] = (x_enc[k] - x_enc[k-1]) / T
    command   = playout buffer's packet due at k (else the last one is held; its reference position
                is carried forward by its reference velocity, for the tracking error)
    virtual   : re-anchored on the command's model state q_n[seq] when link.reanchor, so that
                x_vir[k] = q_n[k - D_c]; otherwise it only double-integrates the received i_c
    u_smc[k]  = SMC(x_vir[k] - x_enc[k], v_vir[k] - v[k])                      (eq. 14-20)
    tau^[k]   = DOB(x_enc[k])                                                   (eq. 4, 9)
    I[k]      = sat(i_c + u_smc + tau^ / K_n);  the DOB takes I (SMC inside its loop) or I - u_smc
    plant     : x, x' from t_k to t_{k+1} under I[k]
    returns   SlaveState(k, x_enc[k], v[k], seq of the command in force)

Nothing here reads a clock or a socket: the caller gives the tick and the arrived packets.
"""

from __future__ import annotations

from common.messages import Command, SlaveState
from common.nominal import NominalDoubleIntegrator
from common.params import Scenario
from common.playout import PlayoutBuffer
from slave.disturbance import ExternalForce
from slave.dob import DisturbanceObserver
from slave.encoder import BackwardDifference, Encoder
from slave.environment import make_environment
from slave.plant import LinearMotor
from slave.smc import SlidingModeController


class SlaveNode:
    def __init__(self, scenario: Scenario):
        s = scenario
        T = s.run.period_s
        self.period_s = T
        x0 = s.plant.initial_position_m
        self.plant = LinearMotor(s.plant, T, make_environment(s.environment), ExternalForce(s.disturbance))
        self.encoder = Encoder(s.plant.encoder_resolution_m)
        x0_enc = self.encoder.read(x0)
        self.velocity = BackwardDifference(T, x0_enc)
        self.dob = (
            DisturbanceObserver(s.nominal.mass_kg, s.nominal.force_constant_n_per_a, s.dob.cutoff_rad_s, T, x0_enc)
            if s.dob.enabled
            else None
        )
        self.smc = (
            SlidingModeController(s.smc.alpha, s.smc.beta, s.smc.lambda_, s.smc.mu, s.smc.form, s.nominal.mass_kg,
                                  s.nominal.force_constant_n_per_a, T, s.plant.current_limit_a)
            if s.smc.enabled
            else None
        )
        self.smc_inside_dob = s.smc.injection == "inside_dob"
        self.virtual = NominalDoubleIntegrator(s.nominal.mass_kg, s.nominal.force_constant_n_per_a, T, x0)
        self.reanchor = s.link.reanchor
        self.playout = PlayoutBuffer(int(round(s.link.playout_window_s / T)), enabled=s.link.playout,
                                    quantile=s.link.playout_quantile,
                                    release_ticks=int(round(s.link.playout_release_s / T)),
                                    headroom_ticks=int(round(s.link.playout_headroom_s / T)))
        self.inv_k_n = 1.0 / s.nominal.force_constant_n_per_a
        # Signals of the last tick, for telemetry and recording.
        self.command_current_a = 0.0
        self.command_seq = -1
        self.command_reference_m = x0  # x_master(t - D_c(t)) for the tracking error
        self.forward_delay_ticks = -1  # D_c(t) / T: regulated forward delay of the command stream
        self._command: Command | None = None
        self._command_tick = 0
        self.position_encoder_m = x0_enc
        self.velocity_m_per_s = 0.0
        self.u_smc_a = 0.0
        self.dob_estimate_n = 0.0
        self.current_a = 0.0
        self.commands_received = 0
        # Runtime safety (slave/safety.py; the lockstep simulator leaves both None, so step() is unchanged):
        # deceleration of a rest ramp in progress (m/s^2) and soft position limits (lo, hi) of the virtual slave.
        self.rest_ramp_m_per_s2: float | None = None
        self.soft_limits: tuple[float, float] | None = None
        # Re-joining the master's model: when re-anchoring would make the virtual slave jump by more than
        # rejoin_threshold_m (the first command after a rest, the model having moved on meanwhile; or the
        # playout delay having grown by several ticks, so that the held-and-extrapolated virtual slave is
        # ahead of the command now due), the virtual slave is not put onto the model state, which the SMC
        # would chase at the current limit, but onto it plus the offset between them, and that offset
        # decays as a critically damped second-order system: x_vir = q_n + e, e'' = -2 w e' - w^2 e.
        # Without loss the re-anchor is exact (the same integrator on both sides), and a bridged lost
        # command leaves nanometres, so the lockstep scenarios never re-join after their warm-up.
        self.rejoin_rad_s = 10.0
        self.rejoin_threshold_m = 10e-6
        self._rejoin_pending = False
        self._rejoin: list[float] | None = None  # [e, e'] while re-joining

    def rest(self) -> None:
        """Link lost (real-time runtime only; the lockstep simulator never calls it): stop using commands.

        Rest policy: i_c = 0 from now on, and the virtual slave is put at rest where the real slave
        is (last encoder position, velocity 0), so the SMC and DOB stop the motor and hold it there
        (in contact: against the wall with the force of that instant, not deeper); pending commands
        are discarded and the playout buffer starts afresh (a returning master may restart its tick
        counter). The next command played re-anchors the virtual slave as usual.
        """
        self.command_current_a = 0.0
        self._command = None
        self.virtual.set_state(self.position_encoder_m, 0.0)
        self.virtual.last_acceleration_m_per_s2 = 0.0
        self.playout.reset()
        self._rejoin_pending = True
        self._rejoin = None

    def rest_ramped(self, deceleration_m_per_s2: float) -> None:
        """Rest with bounded deceleration (real-time runtime only): as :meth:`rest`, but the virtual
        slave starts where the real slave is with the virtual slave's velocity, which then ramps to 0
        at ``deceleration_m_per_s2`` (i_c = 0 meanwhile); SMC and DOB make the motor follow it. A
        deceleration of 0 or infinity is :meth:`rest` (velocity 0 at once)."""
        if not (deceleration_m_per_s2 > 0 and deceleration_m_per_s2 != float("inf")):
            self.rest_ramp_m_per_s2 = None
            self.rest()
            return
        v = self.virtual.velocity_m_per_s
        self.rest()
        self.virtual.set_state(self.position_encoder_m, v)
        self.rest_ramp_m_per_s2 = float(deceleration_m_per_s2)

    def _ramp_step(self) -> None:
        virtual, T = self.virtual, self.period_s
        v = virtual.velocity_m_per_s
        dv = self.rest_ramp_m_per_s2 * T
        if abs(v) <= dv:
            a = -v / T
            self.rest_ramp_m_per_s2 = None  # at rest after this tick
        else:
            a = -self.rest_ramp_m_per_s2 if v > 0 else self.rest_ramp_m_per_s2
        virtual.position_m += T * v + 0.5 * T * T * a
        virtual.velocity_m_per_s = 0.0 if self.rest_ramp_m_per_s2 is None else v + T * a
        virtual.last_acceleration_m_per_s2 = a

    def _rejoin_step(self) -> None:
        """Advance the re-join offset e by one period (exact for e'' constant over it) and carry it
        into the virtual slave; drop it once below 0.1 um and 10 um/s."""
        rj, T, w = self._rejoin, self.period_s, self.rejoin_rad_s
        e, de = rj
        a = -2.0 * w * de - w * w * e
        e_new = e + T * de + 0.5 * T * T * a
        de_new = de + T * a
        virtual = self.virtual
        virtual.position_m += e_new - e
        virtual.velocity_m_per_s += de_new - de
        if abs(e_new) < 1e-7 and abs(de_new) < 1e-5:
            self._rejoin = None
        else:
            rj[0], rj[1] = e_new, de_new

    def _clamp_virtual(self) -> None:
        lo, hi = self.soft_limits
        virtual = self.virtual
        x = virtual.position_m
        if x < lo or x > hi:
            virtual.position_m = lo if x < lo else hi
            virtual.velocity_m_per_s = 0.0
            virtual.last_acceleration_m_per_s2 = 0.0

    @property
    def resting_ramp(self) -> bool:
        return self.rest_ramp_m_per_s2 is not None

    def receive(self, tick: int, command: Command, measure: bool = True) -> None:
        """``measure=False``: arrived late because this process was stalled (PlayoutBuffer.push)."""
        self.commands_received += 1
        self.playout.push(tick, command.seq, command, measure)

    def step(self, tick: int) -> SlaveState:
        T = self.period_s
        plant = self.plant
        x_enc = self.encoder.read(plant.x)
        v = self.velocity.update(x_enc)
        virtual = self.virtual

        cmd = self.playout.pop(tick)
        if cmd is not None:
            if self.reanchor:
                rj = self._rejoin
                gap = virtual.position_m - cmd.model_position_m
                if self._rejoin_pending or abs(gap - (rj[0] if rj is not None else 0.0)) > self.rejoin_threshold_m:
                    self._rejoin_pending = False
                    rj = self._rejoin = [gap, virtual.velocity_m_per_s - cmd.model_velocity_m_per_s]
                if rj is None:
                    virtual.set_state(cmd.model_position_m, cmd.model_velocity_m_per_s)
                else:
                    virtual.set_state(cmd.model_position_m + rj[0], cmd.model_velocity_m_per_s + rj[1])
            self.command_current_a = cmd.current_a
            self.command_seq = cmd.seq
            self._command = cmd
            self._command_tick = tick
            if self.rest_ramp_m_per_s2 is not None:
                self.rest_ramp_m_per_s2 = None  # a command played ends a rest ramp
        c = self._command
        if c is not None:
            # The master position the slave should be at now, x_master(t - D_c): the command in force,
            # carried forward by its reference velocity over the ticks it is being held for a
            # missing successor (not for a regulated delay that grew: then the due tick stands still).
            po = self.playout
            ahead = tick - po.offset_ticks - c.seq if po.enabled and po.offset_ticks is not None \
                else tick - self._command_tick
            if ahead < 0:
                ahead = 0
            self.forward_delay_ticks = tick - c.seq - ahead
            self.command_reference_m = c.reference_position_m + c.reference_velocity_m_per_s * ahead * T
        i_c = self.command_current_a

        u = self.smc.step(virtual.position_m - x_enc, virtual.mean_velocity_m_per_s - v) if self.smc else 0.0
        tau_hat = self.dob.estimate(x_enc) if self.dob else 0.0
        current = plant.saturate(i_c + u + tau_hat * self.inv_k_n)
        if self.dob:
            self.dob.record_current(current if self.smc_inside_dob else current - u)
        if self.rest_ramp_m_per_s2 is None:
            virtual.step(i_c)
            if self._rejoin is not None:
                self._rejoin_step()
        else:
            self._ramp_step()
        if self.soft_limits is not None:
            self._clamp_virtual()
        plant.step(current, tick * T)

        self.position_encoder_m = x_enc
        self.velocity_m_per_s = v
        self.u_smc_a = u
        self.dob_estimate_n = tau_hat
        self.current_a = current
        return SlaveState(tick, tick * T, self.command_seq, x_enc, v)

"""The slave's control law, one tick at a time (Fig. 5): playout, virtual slave, SMC, DOB -> motor current.

The drive (drives/interface.py) gives the encoder position x_enc[k]; the node returns the current:

    sense(x_enc[k], n)   v[k] = (x_enc[k] - x_enc[k-n]) / (n T)      (n > 1: the node was not run for n - 1 ticks)
    control(k):
      command   = playout buffer's packet due at k (else the last one is held; its reference position
                  is carried forward by its reference velocity, for the tracking error)
      virtual   : re-anchored on the command's model state q_n[seq] (link.reanchor), x_vir[k] = q_n[k - D_c],
                  through a decaying offset after a gap; otherwise it only double-integrates the received i_c;
                  i_c clipped and x_vir kept inside the setpoint limits (slave/limits.py)
      u_smc[k]  = SMC(e[k], v_vir[k] - v[k]),  e[k] = x_vir[k] - x_enc[k]         (eq. 14-20)
                  (e[k], the following error, is kept for the supervisor's monitor: slave/monitor.py)
      tau^[k]   = DOB(x_enc[k])                                                   (eq. 4, 9)
      I[k]      = sat(i_c + u_smc + tau^ / K_n);  the DOB takes I (SMC inside its loop) or I - u_smc

Modes (set by the supervisor, slave/supervisor.py): FOLLOW (the above), STOP (a controlled stop: the
setpoint, kept in the virtual slave, starts at the measured position and velocity and decelerates at
a_stop, i_c = 0; then HOLD), HOLD (the setpoint stands), both tracked not by the SMC but by a PD law
of their own with the DOB (a stop must not depend on the controller that may have caused it),

    I = sat((a_n / K_n)(a_sp + kp (x_sp - x_enc) + kd (v_sp - v)) + tau^ / K_n)

with tau^ held where it is once the reading x_enc has stood unchanged for longer than ``safety.standstill_hold_s``
(also before the first command) while |tau^| <= F_hold: an axis that has come to rest needs no more force than
it has, and a reading that stands may be a stuck encoder, on which the DOB's integral action would wind the
force on from a residual error of a few counts until the real axis breaks away and runs; the first count lets
it go again. The price: no integral action pulls a held axis back to its setpoint once it has stood (a load
that changes while it holds leaves it up to (F_c + dF) / (a_n kp) off, hundreds of um). Above F_hold the hold
is retreating from a contact and runs on the live estimate: a held one would keep the setpoint backing away
from an axis held in its friction, which then lets go of the wall at once (and with a stuck reading the wind-up
is then fast enough for slave/encoder_plausibility.py). (Held at the value of the last count instead, a stop's
last moving estimate, its sliding friction, breaks a settled axis away.) Following, the SMC and the DOB run
unheld: a contact pressed through its command changes the force with the axis still (encoder_plausibility
judges that),

where in HOLD the setpoint backs away (at a bounded speed) while the DOB's disturbance estimate is
above F_hold, so that a stopped slave lets go of a contact gently and does not keep pressing into it
harder than F_hold; OFF (torque off: I = 0,
the setpoint tracks the measured position). A command played in STOP or HOLD resumes FOLLOW, the SMC
starting afresh (the supervisor only lets commands reach the playout buffer when following is allowed).

After a gap of n > 1 periods (a stalled process: the drive held the last current meanwhile) the DOB
estimates over the uneven span (slave/dob.py; where the drive switched itself off in the gap, its estimate of
before goes: drive_fault), the SMC takes sigma's whole increment over the gap, its proportional
part scaled down by the hold it expects next (slave/smc.py), and the setpoint is brought to the present,
advanced over the n - 1 periods it missed (then re-anchored on the command due now, if one is played),
before the control law runs; a stop or hold begun on this tick is already at the present and is not
advanced. A stop begun on the sample after a gap starts from its velocity, the mean over the gap, and is
set again to x_vir = x_enc, v_vir = v on the next on-time sample, and run again from there if that mean had
already brought it to a hold (the axis may be moving fast where the mean said it was nearly still: a wall
pushing it back while the drive was off).
Nothing here reads a clock or a socket.
"""

from __future__ import annotations

from typing import Final

from common.messages import Command, SlaveState
from common.nominal import NominalDoubleIntegrator
from common.params.control import DobParams, SmcParams
from common.params.link import LinkParams
from common.params.motion import NominalParams, PlantParams
from common.params.safety import SafetyParams
from common.params.ticks import at_least_one_tick
from common.playout import NO_DUE, playout_buffer
from common.velocity import BackwardDifference
from slave.dob import DisturbanceObserver
from slave.limits import SetpointLimits
from slave.smc import SlidingModeController

FOLLOW: Final = 0
STOP: Final = 1
HOLD: Final = 2
OFF: Final = 3
_NAN: Final = float("nan")
MODE_NAMES = ("follow", "stop", "hold", "off")
# The re-join offset's state (SlaveNode.rejoin): NONE, the virtual slave is on the master's model state (an
# exact re-anchor); PENDING, the next re-anchor re-joins whatever it would jump (after a rest); DECAYING, the
# virtual slave is the model state plus an offset (rejoin_offset_m, rejoin_velocity_m_per_s) that decays.
REJOIN_NONE: Final = 0
REJOIN_PENDING: Final = 1
REJOIN_DECAYING: Final = 2
REJOIN_NAMES = ("none", "pending", "decaying")
# Where the setpoint stands against the present (SlaveNode.setpoint_anchor): TRACKING, it moved with the ticks
# (after a gap it is advanced over the periods it missed); NOW, a stop or hold set from this tick's measured
# state, already at the present (no catch-up over the gap: the setpoint would run its ramp on for the missed
# periods, from a state of now); NOW_REANCHOR, such a stop started on a sample after a gap (its velocity the
# mean over the gap), to be anchored again on the next on-time sample, the axis's speed now (the drive may
# have dropped the current in the gap); REANCHOR, that anchoring still to do.
SETPOINT_TRACKING: Final = 0
SETPOINT_NOW: Final = 1
SETPOINT_NOW_REANCHOR: Final = 2
SETPOINT_REANCHOR: Final = 3
# The encoder's readings (SlaveNode.sensing): AWAITING, before the first (sense): the velocity and the DOB start
# from the initial position; PRIMED, the first reading primed them (no motion before it), later ones update them.
SENSING_AWAITING: Final = 0
SENSING_PRIMED: Final = 1


class SlaveNode:
    def __init__(self, period_s: float, plant: PlantParams, nominal: NominalParams, dob: DobParams, smc: SmcParams,
                 link: LinkParams, safety: SafetyParams):
        """The tables it uses: ``plant`` (the start position, the current limit), ``nominal`` (the model), ``dob``,
        ``smc``, ``link`` (the playout, the re-anchor), ``safety`` (the setpoint limits, the stop and hold laws)."""
        T = period_s
        self.period_s = T
        x0 = plant.initial_position_m
        x0_enc = x0  # until the first reading (sense) primes the velocity and the DOB with the encoder's
        self.sensing = SENSING_AWAITING
        self.velocity = BackwardDifference(T, x0_enc)
        self.dob = (
            DisturbanceObserver(nominal.mass_kg, nominal.force_constant_n_per_a, dob.cutoff_rad_s, T, x0_enc)
            if dob.enabled
            else None
        )
        self.smc = (
            SlidingModeController(smc.alpha, smc.beta, smc.lambda_, smc.mu, smc.form, nominal.mass_kg,
                                  nominal.force_constant_n_per_a, T, plant.current_limit_a)
            if smc.enabled
            else None
        )
        self.smc_inside_dob = smc.injection == "inside_dob"
        self.virtual = NominalDoubleIntegrator(nominal.mass_kg, nominal.force_constant_n_per_a, T, x0)
        self.reanchor = link.reanchor
        self.playout = playout_buffer(link, T)
        self.limits = SetpointLimits(safety, nominal, T)
        self.current_limit_a = plant.current_limit_a
        # a first reading farther than this from the start position is where the axis is (sense): more than the
        # encoder's own rounding of the start position (the simulated axis starts there)
        self.start_tolerance_m = max(plant.encoder_resolution_m, 1e-9)
        self.inv_k_n = 1.0 / nominal.force_constant_n_per_a
        self.hold_force_n = safety.hold_force_max_n
        self.hold_retreat_m_per_s = safety.hold_retreat_speed_m_per_s
        self.stop_deceleration_m_per_s2 = safety.stop_deceleration_m_per_s2
        self.stop_kp, self.stop_kd = safety.stop_kp_1_per_s2, safety.stop_kd_1_per_s
        # In STOP and HOLD, once the reading has stood this long the DOB's estimate is held (no integral action
        # on a reading that may be stuck); the periods it has stood so far.
        self.standstill_ticks = at_least_one_tick(safety.standstill_hold_s, T)
        # a held command's reference is carried forward at most this long (the bridge the watchdog allows: past it,
        # the slave rests; a due tick far ahead of the command in force, in a starved run, carried it metres)
        self.reference_hold_ticks = at_least_one_tick(safety.command_watchdog_s, T)
        self.still_periods = 0
        self.a_n_over_k_n = nominal.mass_kg / nominal.force_constant_n_per_a
        self.mode = FOLLOW
        # Where the setpoint stood when the present hold began, and how many holds have begun: the hold's
        # retreat from a push (``hold_retreat_m``) is measured from there, for the supervisor to tell.
        self.hold_origin_m = x0
        self.holds = 0
        # Signals of the last tick, for telemetry and recording.
        self.command_current_a = 0.0
        self.command_seq = -1
        self.command_reference_m = x0  # x_master(t - D_c(t)) for the tracking error
        self.forward_delay_ticks = -1  # D_c(t) / T: regulated forward delay of the command stream
        self._command: Command | None = None
        self._command_tick = 0
        self.position_encoder_m = x0_enc
        self.velocity_m_per_s = 0.0
        self.periods = 1  # periods since the previous sense()
        self.u_smc_a = 0.0
        self.u_stop_a = 0.0  # the stop/hold law's current (STOP, HOLD)
        self.following_error_m = 0.0  # x_vir - x_enc of the last period run in FOLLOW (0 after a mode change)
        self.dob_estimate_n = 0.0
        self.current_a = 0.0
        # Re-joining the master's model: when re-anchoring would make the virtual slave jump by more than
        # rejoin_threshold_m (the first command after a rest, the model having moved on meanwhile; or the
        # playout delay having grown by several ticks, so that the held-and-extrapolated virtual slave is
        # ahead of the command now due), the virtual slave is not put onto the model state, which the SMC
        # would chase at the current limit, but onto it plus the offset between them, and that offset
        # decays as a critically damped second-order system: x_vir = q_n + e, e'' = -2 w e' - w^2 e.
        # Without loss the re-anchor is exact (the same integrator on both sides), and a bridged lost
        # command leaves nanometres, so the lockstep scenarios never re-join after their warm-up. The re-join goes
        # no further than where it began and the model (_rejoin_within).
        self.rejoin_rad_s = 10.0
        self.rejoin_threshold_m = 10e-6
        self.rejoin = REJOIN_NONE
        self.rejoin_offset_m = 0.0  # e, while DECAYING
        self.rejoin_velocity_m_per_s = 0.0  # e'
        self.rejoin_from_m = x0  # x_vir where the re-join began: x_vir goes no further than it and the model
        self.rejoin_from_rest = False  # the re-join began at a rest's end (the bound applies: _rejoin_within)
        self.setpoint_anchor = SETPOINT_TRACKING

    # ----------------------------------------------------------------------------- mode changes (supervisor)

    def _drop_command(self) -> None:
        self.command_current_a = 0.0
        self.following_error_m = 0.0
        self._command = None
        self.playout.clear_pending()
        self.rejoin = REJOIN_PENDING

    def stop(self, from_rest: bool = False) -> None:
        """Controlled stop from the measured state: x_vir = x_enc, v_vir = v (0 ``from_rest``: a stop for
        too much force must not run on into the contact), then decelerate at a_stop."""
        self._drop_command()
        self.virtual.set_state(self.position_encoder_m, 0.0 if from_rest else self.velocity_m_per_s)
        self.virtual.last_acceleration_m_per_s2 = 0.0
        self.mode = STOP
        self.setpoint_anchor = SETPOINT_NOW_REANCHOR if self.periods != 1 and not from_rest else SETPOINT_NOW

    def hold(self) -> None:
        """Stand where the axis is (after a torque off: the re-enabled axis holds before it may follow again)."""
        self._drop_command()
        self.virtual.set_state(self.position_encoder_m, 0.0)
        self.virtual.last_acceleration_m_per_s2 = 0.0
        self.mode = HOLD
        self.setpoint_anchor = SETPOINT_NOW
        self._hold_begun()

    def _hold_begun(self) -> None:
        # inside the soft limits, where the hold's setpoint is kept (_retreat_step): a hold begun outside them
        # is brought in on its first tick, which is not a retreat from a push
        self.hold_origin_m = self.limits.box(self.virtual.position_m)
        self.holds += 1

    @property
    def hold_retreat_m(self) -> float:
        """In HOLD, how far the setpoint has backed away from where the hold began (0 in the other modes)."""
        return abs(self.virtual.position_m - self.hold_origin_m) if self.mode == HOLD else 0.0

    def drive_fault(self) -> None:
        """The drive switched itself off during the last gap (its setpoint watchdog): the current over the gap is
        not known, so the DOB's estimate of before it goes (slave/dob.py reset)."""
        if self.dob is not None:
            self.dob.reset()

    def torque_off(self) -> None:
        self._drop_command()
        self.mode = OFF

    def new_sender(self) -> None:
        """A new command stream (a new epoch: its own tick counter): forget the delay measurements too."""
        self.playout.reset()

    # ----------------------------------------------------------------------------- per tick

    def receive(self, tick: int, command: Command, measure: bool = True) -> None:
        """``measure=False``: arrived late because this process was stalled (PlayoutBuffer.push)."""
        self.playout.push(tick, command.seq, command, measure)

    def sense(self, position_encoder_m: float, periods: int = 1) -> None:
        if self.sensing == SENSING_AWAITING:  # the first reading: no motion before it
            self.sensing = SENSING_PRIMED
            self.velocity.prime(position_encoder_m)
            if self.dob is not None:
                self.dob.prime(position_encoder_m)
            if self._command is None and abs(position_encoder_m - self.virtual.position_m) > self.start_tolerance_m:
                # the axis is not where [plant] starts it (a real drive): held where it is, not pulled to the
                # start position before any command; the first command played re-joins from here (_play)
                self.virtual.set_state(position_encoder_m, 0.0)
                self.hold_origin_m = position_encoder_m
        self.still_periods = self.still_periods + periods if position_encoder_m == self.position_encoder_m else 0
        self.position_encoder_m = position_encoder_m
        self.velocity_m_per_s = self.velocity.update(position_encoder_m, periods)
        self.periods = periods

    def _ramp_acceleration(self) -> float:
        """The stop ramp's acceleration over the coming period: -a_stop sgn v, or what brings v to 0 within it."""
        v, T, a_stop = self.virtual.velocity_m_per_s, self.period_s, self.stop_deceleration_m_per_s2
        if abs(v) <= a_stop * T:
            return -v / T
        return -a_stop if v > 0 else a_stop

    def _ramp_step(self) -> None:
        virtual, T = self.virtual, self.period_s
        v = virtual.velocity_m_per_s
        a = self._ramp_acceleration()
        if abs(v) <= self.stop_deceleration_m_per_s2 * T:
            self.mode = HOLD  # at rest after this tick
        virtual.position_m += T * v + 0.5 * T * T * a
        virtual.velocity_m_per_s = 0.0 if self.mode == HOLD else v + T * a
        virtual.last_acceleration_m_per_s2 = a
        if self.mode == HOLD:  # the stop ended here (only a STOP steps the ramp)
            self._hold_begun()

    def _catch_up(self, n: int) -> None:
        """After a gap: advance the setpoint over the n periods it missed, as it would have moved (under the held
        command's current, the stop ramp, the hold's retreat), before a command due now re-anchors it: then the
        re-anchor finds it where the model is, and a time jump is not taken for a gap to re-join."""
        if self.mode == FOLLOW:
            virtual, i_c = self.virtual, self.command_current_a
            for _missed in range(n):
                virtual.step(i_c)
                if self.rejoin == REJOIN_DECAYING:
                    self._rejoin_step()
            self._clip(self._command)
        elif self.mode == STOP or self.mode == HOLD:
            # period by period, as control() would have stepped them: a stop that reached its hold within the
            # gap holds, and retreats, for the periods left; the retreat's acceleration is taken again each
            # period, as its speed comes up to the target (taken once for the whole gap, the speed ran past it)
            for _missed in range(n):
                if self.mode == STOP:
                    self._ramp_step()
                else:
                    self._retreat_step(self._retreat_acceleration())

    def _retreat_acceleration(self) -> float:
        """HOLD: the setpoint's acceleration toward its retreat speed. While the disturbance estimate F^
        is above F_hold the setpoint backs away from it, v_target = -sgn(F^) v_r min(1, (|F^| - F_hold) / F_hold),
        else v_target = 0; the setpoint's speed moves toward v_target at a_stop at most."""
        f = self.dob_estimate_n
        excess = abs(f) - self.hold_force_n
        target = 0.0
        if excess > 0.0:
            target = (-1.0 if f > 0.0 else 1.0) * self.hold_retreat_m_per_s * min(1.0, excess / self.hold_force_n)
        dv = target - self.virtual.velocity_m_per_s
        lim = self.stop_deceleration_m_per_s2 * self.period_s
        dv = lim if dv > lim else (-lim if dv < -lim else dv)
        return dv / self.period_s

    def _retreat_step(self, a: float) -> None:
        """HOLD: one period of the setpoint at acceleration ``a`` (:meth:`_retreat_acceleration`)."""
        virtual, T = self.virtual, self.period_s
        v = virtual.velocity_m_per_s
        virtual.set_state(virtual.position_m + T * v + 0.5 * T * T * a, v + T * a)
        virtual.last_acceleration_m_per_s2 = a
        if self.limits.clip(virtual):  # never retreat beyond a soft limit
            virtual.set_state(self.limits.box(virtual.position_m), 0.0)

    def _rejoin_step(self) -> None:
        """Advance the re-join offset e by one period (exact for e'' constant over it) and carry it
        into the virtual slave, which the nominal step has already moved by T e' (it holds q_n + e and
        q'_n + e'): what is left to add is the offset's own acceleration, T^2 e'' / 2 and T e''. Drop
        the offset once below 0.1 um and 10 um/s."""
        T, w = self.period_s, self.rejoin_rad_s
        e, de = self.rejoin_offset_m, self.rejoin_velocity_m_per_s
        a = -2.0 * w * de - w * w * e
        e_new = e + T * de + 0.5 * T * T * a
        de_new = de + T * a
        virtual = self.virtual
        virtual.position_m += 0.5 * T * T * a
        virtual.velocity_m_per_s += T * a
        if abs(e_new) < 1e-7 and abs(de_new) < 1e-5:
            self.rejoin = REJOIN_NONE
        else:
            self.rejoin_offset_m, self.rejoin_velocity_m_per_s = e_new, de_new

    def _rejoin_within(self, cmd: Command) -> None:
        """A re-join begun at a rest's end (the slave stood; not one of a delay that grew under a moving slave, which
        would stop it short) goes no further than where it began and the model: x_vir = q_n + e, and when the model
        comes toward the start x_0 past the offset still left (e beyond x_0 - q_n), x_vir waits at x_0 (e = x_0 - q_n,
        e' = -q'_n); once the model is past x_0, x_vir is the model. (Added on top of a model moving toward it, the
        offset took the slave past both: into the wall, after a rest in contact or a re-anchor behind it.)"""
        e, room = self.rejoin_offset_m, self.rejoin_from_m - cmd.model_position_m
        if e * (e - room) <= 0.0:  # x_vir not beyond x_0 in the offset's direction
            return
        if e * room > 0.0:  # the model still short of x_0: x_vir waits there
            self.rejoin_offset_m, self.rejoin_velocity_m_per_s = room, -cmd.model_velocity_m_per_s
        else:  # the model at x_0 or past it
            self.rejoin = REJOIN_NONE
            self.rejoin_offset_m = self.rejoin_velocity_m_per_s = 0.0

    def _clip(self, cmd: Command | None) -> None:
        """Keep the virtual slave inside the setpoint limits; a clip is carried into the re-join offset, so that
        the next re-anchor continues from the clipped state instead of jumping back."""
        self._carry_clip(cmd, self.limits.clip(self.virtual))

    def _admit(self, cmd: Command, v_before: float) -> None:
        """:meth:`_clip` of a re-anchor: ``v_before``, the velocity the virtual slave's own integration gave, also
        bounds the re-anchor's velocity change (a float, not an optional one: nothing boxed per command)."""
        self._carry_clip(cmd, self.limits.admit(self.virtual, v_before))

    def _carry_clip(self, cmd: Command | None, clipped: bool) -> None:
        virtual = self.virtual
        if clipped and cmd is not None and self.reanchor:
            self.rejoin = REJOIN_DECAYING
            self.rejoin_offset_m = virtual.position_m - cmd.model_position_m
            self.rejoin_velocity_m_per_s = virtual.velocity_m_per_s - cmd.model_velocity_m_per_s
            self.rejoin_from_m = virtual.position_m
            self.rejoin_from_rest = False

    def _play(self, tick: int, cmd: Command) -> None:
        virtual = self.virtual
        if self.reanchor:
            v_before = virtual.velocity_m_per_s
            rejoin = self.rejoin
            gap = virtual.position_m - cmd.model_position_m
            offset = self.rejoin_offset_m if rejoin == REJOIN_DECAYING else 0.0
            if rejoin == REJOIN_PENDING or abs(gap - offset) > self.rejoin_threshold_m:
                self.rejoin_from_rest = rejoin == REJOIN_PENDING
                rejoin = self.rejoin = REJOIN_DECAYING
                self.rejoin_offset_m = gap
                self.rejoin_velocity_m_per_s = virtual.velocity_m_per_s - cmd.model_velocity_m_per_s
                self.rejoin_from_m = virtual.position_m
            if rejoin == REJOIN_DECAYING and self.rejoin_from_rest:
                self._rejoin_within(cmd)
            if self.rejoin == REJOIN_DECAYING:
                virtual.set_state(cmd.model_position_m + self.rejoin_offset_m,
                                  cmd.model_velocity_m_per_s + self.rejoin_velocity_m_per_s)
            else:
                virtual.set_state(cmd.model_position_m, cmd.model_velocity_m_per_s)
            self._admit(cmd, v_before)
        self.command_current_a = self.limits.feedforward(cmd.current_a)
        self.command_seq = cmd.seq
        self._command = cmd
        self._command_tick = tick
        if self.mode != FOLLOW:  # a command played ends a stop or a hold; the SMC starts afresh
            self.mode = FOLLOW
            self.u_stop_a = 0.0
            if self.smc is not None:
                self.smc.reset()

    def control(self, tick: int) -> float:
        T = self.period_s
        x_enc, v, periods = self.position_encoder_m, self.velocity_m_per_s, self.periods
        virtual = self.virtual
        anchor = self.setpoint_anchor
        if anchor == SETPOINT_NOW:
            anchor = SETPOINT_TRACKING
        elif anchor == SETPOINT_NOW_REANCHOR:
            anchor = SETPOINT_REANCHOR
        elif periods != 1:
            self._catch_up(periods - 1)  # the setpoint to now: it stood at the tick after the last one run
        if anchor == SETPOINT_REANCHOR and periods == 1:
            anchor = SETPOINT_TRACKING
            if self.mode == STOP or self.mode == HOLD:  # begun on the gap's mean: again, from the speed found
                virtual.set_state(x_enc, v)
                virtual.last_acceleration_m_per_s2 = 0.0
                self.mode = STOP
        self.setpoint_anchor = anchor
        cmd: Command | None = self.playout.pop(tick)
        if cmd is not None and self.mode != OFF:
            self._play(tick, cmd)  # the virtual slave on the model state of the tick due now
        c = self._command
        if c is not None:
            # The master position the slave should be at now, x_master(t - D_c): the command in force,
            # carried forward by its reference velocity over the ticks it is being held for a
            # missing successor (not for a regulated delay that grew: then the due tick stands still).
            due = self.playout.due_tick(tick)
            ahead = due - c.seq if due != NO_DUE else tick - self._command_tick
            if ahead < 0:
                ahead = 0
            self.forward_delay_ticks = tick - c.seq - ahead
            if ahead > self.reference_hold_ticks:
                ahead = self.reference_hold_ticks
            self.command_reference_m = c.reference_position_m + c.reference_velocity_m_per_s * ahead * T
        mode = self.mode
        dob, smc = self.dob, self.smc
        if mode == OFF:
            virtual.set_state(x_enc, 0.0)
            virtual.last_acceleration_m_per_s2 = 0.0
            tau_hat = dob.estimate(x_enc, periods) if dob else 0.0
            if dob:
                dob.record_current(0.0)
            self.u_smc_a = self.u_stop_a = 0.0
            self.dob_estimate_n = tau_hat
            self.current_a = 0.0
            return 0.0
        lim = self.current_limit_a
        if mode == FOLLOW:
            i_c = self.command_current_a
            e = self.following_error_m = virtual.position_m - x_enc
            u = smc.step(e, virtual.mean_velocity_m_per_s - v, periods) if smc else 0.0
        else:  # STOP, HOLD: the stop law, a PD on the setpoint with the setpoint's acceleration fed forward
            i_c = 0.0
            a_sp = self._ramp_acceleration() if mode == STOP else self._retreat_acceleration()
            u = self.a_n_over_k_n * (a_sp + self.stop_kp * (virtual.position_m - x_enc)
                                     + self.stop_kd * (virtual.velocity_m_per_s - v))
        tau_hat = dob.estimate(x_enc, periods) if dob else 0.0
        if ((mode != FOLLOW or self._command is None) and self.still_periods > self.standstill_ticks
                and -self.hold_force_n <= self.dob_estimate_n <= self.hold_force_n):
            tau_hat = self.dob_estimate_n  # held: the reading stands (the DOB runs on, on the current it gets)
        total = i_c + u + tau_hat * self.inv_k_n
        current = lim if total > lim else (-lim if total < -lim else total)
        if current != total and mode == FOLLOW and smc is not None:
            # back-calculation: the SMC's state is the part of the current actually applied
            u = smc.back_calculate(current - i_c - tau_hat * self.inv_k_n)
        if dob:
            dob.record_current(current if self.smc_inside_dob or mode != FOLLOW else current - u)
        if mode == FOLLOW:
            virtual.step(i_c)
            if self.rejoin == REJOIN_DECAYING:
                self._rejoin_step()
            self._clip(self._command)
            self.u_smc_a = u
        else:
            if mode == STOP:
                self._ramp_step()
            else:
                self._retreat_step(a_sp)
            self.u_smc_a = 0.0
            self.u_stop_a = u
        self.limits.tick_done(periods)
        self.dob_estimate_n = tau_hat
        self.current_a = current
        return current

    def state(self, tick: int) -> SlaveState:
        return SlaveState(tick, tick * self.period_s, self.command_seq, self.position_encoder_m,
                          self.velocity_m_per_s, _NAN)

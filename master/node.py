"""The master side, one tick at a time: reference, CDOB, PD position controller, nominal model.

At local tick k (time t_k = k T), with the slave states that arrived since the last tick:

    state      = playout buffer's packet due at k (else the last one is held)
    (anchor: the model and the reference's aligned start begin at the slave's position; master/reference.py)
    x^, v^     = CDOB(q_n[k], q'_n[k], x_s(t - D_m), v_s(t - D_m))          (eq. 6-8)
                 (cdob.lag_compensation: the state paired, on arrival, with q_n at its command_seq;
                 q_n[k], q'_n[k] recorded as the model of command k: master.cdob)
    i_c[k]     = PD(x_r(t_k), v_r(t_k), (v_r(t_k + T) - v_r(t_k)) / T; x^, v^)
    q_n        : nominal model from k to k+1 under i_c[k]
    (after a gap of n > 1 periods, the ticks not run: q_n first advances n - 1 periods under the last i_c)
    returns    Command(k, i_c[k], q_n[k], q'_n[k], x_r(t_k), v_r(t_k))

Nothing here reads a clock or a socket.
"""

from __future__ import annotations

from common.messages import Command, SlaveState
from common.nominal import NominalDoubleIntegrator
from common.params.control import CdobParams, ControllerParams
from common.params.link import LinkParams
from common.params.motion import NominalParams, PlantParams, ReferenceParams
from common.params.start import StartParams
from common.playout import playout_buffer
from master.cdob import CommunicationDisturbanceObserver
from master.controller import PositionController
from master.reference import make_aligned
from common.params.ticks import seconds_to_ticks



class MasterNode:
    def __init__(self, period_s: float, plant: PlantParams, nominal: NominalParams, cdob: CdobParams,
                 controller: ControllerParams, link: LinkParams, reference: ReferenceParams, start: StartParams):
        """The tables it uses: ``plant`` (the start position, the current limit), ``nominal`` (the model), ``cdob``,
        ``controller``, ``link`` (the playout), ``reference`` and ``start`` (its aligned start)."""
        T = period_s
        self.period_s = T
        x0 = plant.initial_position_m
        self.reference = make_aligned(reference, start)
        self.model = NominalDoubleIntegrator(nominal.mass_kg, nominal.force_constant_n_per_a, T, x0)
        self.cdob = CommunicationDisturbanceObserver(cdob.cutoff_rad_s, T, cdob.lag_compensation,
                                                     seconds_to_ticks(cdob.lag_history_s, T),
                                                     cdob.lag_gate_full_m, cdob.lag_gate_zero_m,
                                                     cdob.lag_gate_release_s, cdob.enabled)
        self.controller = PositionController(controller, nominal.mass_kg, nominal.force_constant_n_per_a,
                                             plant.current_limit_a)
        self.playout = playout_buffer(link, T)
        # Last slave state in use, and signals of the last tick.
        self.slave_position_m = x0
        self.slave_velocity_m_per_s = 0.0
        self.slave_seq = -1
        self.reference_m = x0
        self.estimate_m = x0
        self.estimate_m_per_s = 0.0
        self.current_a = 0.0

    def anchor(self, position_m: float, t_s: float = 0.0) -> None:
        """Start the model, the held slave state and the reference (its aligned start, [start]) at the
        slave's position: before tick 0, or at t_s when the master (re)joins a slave."""
        self.model.set_state(position_m, 0.0)
        self.cdob.forget()
        self.reference.align(t_s, position_m)
        self.slave_position_m = position_m

    def reset_link(self) -> None:
        """Slave lost (a lost link, a conflict, a restarted slave; in the simulator a device master not run past the
        slave's watchdog): forget the playout history, since a returning slave may restart its tick counter."""
        self.playout.reset()

    def receive(self, tick: int, state: SlaveState, measure: bool = True) -> None:
        """``measure=False``: arrived late because this process was stalled (PlayoutBuffer.push)."""
        self.playout.push(tick, state.seq, state, measure)

    def step(self, tick: int, periods: int = 1) -> Command:
        T = self.period_s
        if periods > 1:  # ticks not run (a device master stalled): the model ran on under the held current
            for _missed in range(periods - 1):
                self.model.step(self.current_a)
        st: SlaveState | None = self.playout.pop(tick)
        if st is not None:
            self.slave_position_m = st.position_m
            self.slave_velocity_m_per_s = st.velocity_m_per_s
            self.slave_seq = st.seq
            if self.cdob.lag_compensation:
                self.cdob.pair(st.command_seq)
        model = self.model
        xm, vm = model.position_m, model.velocity_m_per_s
        vmean = model.mean_velocity_m_per_s
        cdob = self.cdob
        x_hat, v_hat = cdob.update(xm, vmean, self.slave_position_m, self.slave_velocity_m_per_s)
        if cdob.lag_compensation:
            cdob.record(tick, xm, vmean)
        t = tick * T
        ref = self.reference
        x_r = ref.position(t)
        v_r = ref.velocity(t)
        a_r = (ref.velocity(t + T) - v_r) / T
        i_c = self.controller.current(x_r, v_r, a_r, x_hat, v_hat)
        model.step(i_c)
        self.reference_m = x_r
        self.estimate_m = x_hat
        self.estimate_m_per_s = v_hat
        self.current_a = i_c
        return Command(tick, t, i_c, xm, vm, x_r, v_r)

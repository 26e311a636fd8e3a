"""The slave station: one slave tick, read -> update -> write, as the lockstep simulator and the process run it.

Per tick k (the caller owns time: t_k = k T), with the inputs of :class:`SlaveInputs` (what arrived since
the last tick, and the peers' liveliness):

    read        feedback = drive.read(t_k)                               drives/interface.py
    latch       each request -> supervisor.engage | release | arm (queued, applied by its update)
    commands    the commands -> supervisor.commands()
    update      state = supervisor.update(k, x_enc, fault, peers_alive)  slave/supervisor.py
    write       a drive fault the supervisor handled is reset; drive.write(t_k, current, enabled)
    sensing     (bilateral, master.kind = "device") EnvironmentSensing.update (slave/environment_sensing.py):
                the force estimate rides on the state, the environment model when one is due
    returns     :class:`SlaveOutputs` (the state with the node's mode and the reported latch, the model)
                and the row of :data:`ROW` (``tick``; ``step`` returns the outputs, and ``row(emit)`` gives
                the row as emit(*values) after it)

The row is named by :data:`ROW` (and :data:`BILATERAL_ROW` after it in a bilateral run): the slave's
signals of the tick, the status the telemetry shows (:data:`STATUS_ROW`; not in the row of a station built
with ``status=False``, the simulator's), and the motor's ground truth where the drive is a simulation
(``truth``; NaN for a drive that has none). A simulated drive is sampled without a feedback object
(``SimulatedDrive.sample`` and its latched ``fault``); the :class:`SlaveOutputs` object is refilled each tick.

A new kind of input (an operator console, say) is a field of :class:`SlaveInputs` and its hand-over in
:meth:`tick`; each caller fills it from its own source (the process from an inbox, the simulator from its
schedule). Nothing here reads a clock or a socket.
"""

from __future__ import annotations

import dataclasses
from typing import TYPE_CHECKING, Callable, Final, TypeVar, cast

from common.latch_requests import LatchRequest, apply_latch_request
from common.messages import CommandMessage, EnvironmentEstimate, SlaveState
from common.params import Scenario
from common.rest_causes import rest_code
from common.row_floats import HeldFloat, code_float, kept_zero
from common.sim_columns import BILATERAL_SLAVE_COLUMNS, SLAVE_COLUMNS
from drives.interface import MotorDrive
from drives.simulated import SimulatedDrive, slave_motor
from slave.supervisor import SlaveSupervisor

if TYPE_CHECKING:  # types only: the bilateral side (and numpy under it) is imported by whoever builds one
    from slave.environment_sensing import EnvironmentSensing
    from common.force_estimate import ForceModel

# The simulator's slave columns first (common/sim_columns.py, in its order), then the status the telemetry adds
# (STATUS_ROW: the e-stop latch, the messages refused, why it rests: common/rest_causes.py), which a station built
# with ``status=False`` (the simulator's, whose series has no column for them) leaves out.
STATUS_ROW: Final = ("estop", "rejected", "rest_cause")
ROW: Final = SLAVE_COLUMNS + STATUS_ROW
BILATERAL_ROW: Final = BILATERAL_SLAVE_COLUMNS
_NAN: Final = float("nan")
R = TypeVar("R")


def row_tuple(*values: float) -> tuple[float, ...]:
    """The station's row as a tuple of its values (what the process records and sends): the ``emit`` of
    :meth:`SlaveStation.tick`."""
    return values


class SlaveInputs:
    """What the station is given for one tick: the commands that arrived since the last one (decoded and
    bounded by the caller), latch requests, the peers' liveliness. ``refused_before``: messages the caller
    refused before the station (the decoder's count so far), for the row's ``rejected``."""

    __slots__ = ("commands", "latch", "peers_alive", "refused_before")

    def __init__(self, commands: list[CommandMessage], latch: list[LatchRequest], peers_alive: bool,
                 refused_before: int = 0):
        self.commands = commands
        self.latch = latch
        self.peers_alive = peers_alive
        self.refused_before = refused_before


class SlaveOutputs:
    """What the tick publishes: ``state`` (with ``mode``, the node's, and ``latch``, the latch as reported)
    and, in a bilateral run when one is due and valid, the environment ``model``. The station refills one
    object every tick: its caller reads it before the next tick."""

    __slots__ = ("state", "mode", "latch", "model")

    def __init__(self, state: SlaveState, mode: int, latch: int, model: EnvironmentEstimate | None):
        self.state = state
        self.mode = mode
        self.latch = latch
        self.model = model


class SlaveStation:
    """``supervisor``, the motor ``drive`` (read and written through the drive interface; ``truth`` the same
    drive where it is a simulation, for the row) and, in a bilateral run, the motor's calibrated force model,
    on which the station builds its environment sensing (from the node's encoder position)."""

    def __init__(self, s: Scenario, supervisor: SlaveSupervisor, drive: MotorDrive,
                 truth: SimulatedDrive | None = None, force_model: ForceModel | None = None, status: bool = True):
        sensing: EnvironmentSensing | None = None
        if force_model is not None:
            from slave.environment_sensing import EnvironmentSensing  # the bilateral side only where there is one

            sensing = EnvironmentSensing(s.estimator, s.run.period_s, force_model, supervisor.node.position_encoder_m)
        self.period_s = s.run.period_s
        self.setpoint_watchdog_s = s.drive.setpoint_watchdog_s
        self.supervisor = supervisor
        self.drive = drive
        self.truth = truth
        # The drive where it is the simulated one (the processes' and the simulator's): the same read and write,
        # called natively in the compiled build rather than through the MotorDrive protocol.
        self.simulated: SimulatedDrive | None = truth if truth is drive else None
        self.sensing = sensing
        self.status = status  # the row has the STATUS_ROW entries
        self._outputs: SlaveOutputs | None = None  # refilled each tick (one object, not one a tick)
        # what the row takes from the tick before the update (step() keeps it for row())
        self._x_slave = self._v_slave = self._x_virtual = _NAN
        self._refused_before = 0
        self._delay = HeldFloat()  # the row's delay_forward, kept while its ticks stay

    @property
    def bilateral(self) -> bool:
        return self.sensing is not None

    def columns(self) -> tuple[str, ...]:
        return (ROW if self.status else SLAVE_COLUMNS) + (BILATERAL_ROW if self.sensing is not None else ())

    def tick(self, k: int, inputs: SlaveInputs) -> tuple[SlaveOutputs, tuple[float, ...]]:
        """One tick: :meth:`step`, then its :meth:`row` as a tuple."""
        out = self.step(k, inputs)
        return out, self.row(row_tuple)

    def step(self, k: int, inputs: SlaveInputs) -> SlaveOutputs:
        """The tick without its row (the module docstring). The signals the row takes before the update are
        kept for :meth:`row`."""
        sup, drive, truth, sim = self.supervisor, self.drive, self.truth, self.simulated
        node = sup.node
        t = k * self.period_s
        if sim is not None:  # (the simulated drive's sample and latched fault: no feedback object a tick)
            x_enc, fault = sim.sample(t), sim.fault
        else:
            fb = drive.read(t)
            x_enc, fault = fb.position_m, fb.fault
        for req in inputs.latch:
            apply_latch_request(sup, req)
        sup.commands(inputs.commands)
        # Signals at t_k, before the plant moves on.
        if truth is not None:
            self._x_slave, self._v_slave = truth.position_m, truth.velocity_m_per_s
        else:
            self._x_slave = self._v_slave = _NAN
        self._x_virtual = node.virtual.position_m
        self._refused_before = inputs.refused_before
        st = sup.update(k, x_enc, fault, inputs.peers_alive)
        if sup.reset_drive_fault:
            drive.reset_fault()
        if sim is not None:
            sim.write(t, sup.current_a, sup.drive_enabled)
        else:
            drive.write(t, sup.current_a, sup.drive_enabled)
        lc = sup.latch_code
        sensing = self.sensing
        est: EnvironmentEstimate | None = None
        if sensing is not None:
            est = sensing.update(k, node.position_encoder_m, sup.current_a if sup.drive_enabled else 0.0,
                                 node.virtual.position_m - node.position_encoder_m, node.u_smc_a, node.periods,
                                 sup.reset_drive_fault)
            fe = sensing.force
            assert fe is not None  # update() sets it
            st = SlaveState(st.seq, st.send_time_s, st.command_seq, st.position_m, st.velocity_m_per_s, fe.force_n)
        out = self._outputs
        if out is None:
            out = self._outputs = SlaveOutputs(st, node.mode, lc, est)
        else:
            out.state, out.mode, out.latch, out.model = st, node.mode, lc, est
        return out

    def row(self, emit: Callable[..., R]) -> R:
        """The row of the tick :meth:`step` ran (:meth:`columns` names its values), as ``emit(value, ...)``:
        :func:`row_tuple` for a tuple, the simulator a ``struct`` packer (a row without the status or bilateral
        entries is emitted from its values, without a tuple built for it)."""
        sup, truth, sensing = self.supervisor, self.truth, self.sensing
        node = sup.node
        out = self._outputs
        assert out is not None  # step() ran
        T = self.period_s
        x_ref, x_enc = node.command_reference_m, node.position_encoder_m
        i_c, u_smc = node.command_current_a, node.u_smc_a
        # (the codes, the regulated delay and a zero contact force, which rarely change, as float objects kept:
        # common/row_floats.py)
        f_env = kept_zero(truth.environment_force_n) if truth is not None else _NAN
        d = node.forward_delay_ticks
        delay = self._delay.of(d, d * T if d >= 0 else _NAN)
        mode, latch_code, resting = code_float(node.mode), code_float(out.latch), code_float(1 if sup.resting else 0)
        if not self.status and sensing is None:
            return emit(x_ref, self._x_slave, self._v_slave, x_enc, self._x_virtual, i_c, u_smc, node.dob_estimate_n,
                        node.current_a, f_env, delay, mode, latch_code, resting, float(node.command_seq))
        row: tuple[object, ...] = (
            x_ref, self._x_slave, self._v_slave, x_enc, self._x_virtual, i_c, u_smc, node.dob_estimate_n,
            node.current_a, f_env, delay, mode, latch_code, resting, float(node.command_seq))
        if self.status:
            latch = sup.latch
            row += (1.0 if latch.state.estop else 0.0,
                    float(self._refused_before + sup.gate.refused + sup.counters.soft_limit + latch.refused),
                    code_float(rest_code(sup.reason)))
        if sensing is not None:
            fe2, e = sensing.force, sensing.estimate
            assert fe2 is not None
            wall = truth.plant.env if truth is not None else None
            row += (fe2.force_n, 1.0 if fe2.in_contact else 0.0, e.stiffness_n_per_m, e.damping_n_s_per_m,
                    e.wall_position_m, e.stiffness_std_n_per_m, e.damping_std_n_s_per_m, e.wall_position_std_m,
                    e.residual_std_n, 1.0 if e.converged else 0.0, getattr(wall, "k", _NAN),
                    getattr(wall, "c", _NAN), getattr(wall, "wall_m", _NAN))
        if emit is row_tuple:  # the processes' tick: the tuple as it is, not copied into another by *row
            return cast(R, row)
        return emit(*row)

    def shut_down(self, t_s: float) -> None:
        """The process's loop ended (however): the drive gets current 0 and enable off at once (safe torque off),
        not left to its own setpoint watchdog. Raises what the drive's write raises."""
        self.drive.write(t_s, 0.0, False)

    def summary(self) -> dict:
        """The run's supervision, link and drive counters and, in a bilateral run, the sensing's: for the
        process's JSON summary (the caller adds what it sent)."""
        sup, truth, sensing = self.supervisor, self.truth, self.sensing
        sv = sup.summary()
        c = sv["counters"]
        bilateral = None
        if sensing is not None:
            bilateral = {"calibration": dataclasses.asdict(sensing.force_model),
                         "estimator_resets": sensing.estimator.resets,
                         "free_space_corrections": sensing.estimator.free_space_corrections}
        return {"supervisor": sv,
                "link": {"commands": c["commands"], "rests": c["rests"], "rests_link": c["rests"].get("link", 0),
                         "rests_watchdog": c["rests"].get("watchdog", 0), "resumes": c["resumes"],
                         "discarded_blocked": c["discarded_blocked"], "stalls": c["stalls"],
                         "stalled_ticks": c["stalled_ticks"], "longest_stall_ticks": c["longest_stall_ticks"],
                         "drive_faults": c["drive_faults"], "torque_offs": c["torque_offs"],
                         "stall_masked_ticks": sup.stall.masked},
                "bilateral": bilateral,
                "drive": {"setpoint_timeouts": truth.trips if truth is not None else None,
                          "held_ticks": truth.held_ticks if truth is not None else None,
                          "setpoint_watchdog_s": self.setpoint_watchdog_s}}


def slave_station(s: Scenario, supervisor: SlaveSupervisor, force_model: ForceModel | None) -> SlaveStation:
    """The slave station of a process on scenario ``s``: its simulated motor (drives/simulated.py) and, in a
    bilateral run, ``force_model``, the motor's calibrated force model (its free-motion calibration, which the
    process's launcher runs before the loop starts: common/lab/commands/slave.py; None outside a bilateral
    run)."""
    drive = slave_motor(s)
    if not s.bilateral:
        return SlaveStation(s, supervisor, drive, drive)
    if force_model is None:
        raise ValueError("a bilateral slave station needs the motor's calibrated force model")
    return SlaveStation(s, supervisor, drive, drive, force_model)

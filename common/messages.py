"""The messages of the link (Fig. 2): command forward, slave state backward, and their envelopes;
and, in a bilateral run (issue 12), the slave's environment model backward on its own key.

``Command`` and ``SlaveState`` are the control content; the envelopes add what the transport and the
receivers' acceptance need (common/stream_gate.py): the sender's epoch (a random number drawn when
its process starts: a restarted sender is recognised; a message is known by its (epoch, tick)), its publish number n and its
CLOCK_MONOTONIC stamp ts. They are small value objects (fields in order, equality, unpacking,
``_replace``, like named tuples, but native classes in the compiled build: built and read every tick),
which the lockstep simulator passes as they are; the real-time transport encodes exactly these fields
(common/codec.py).
"""

from __future__ import annotations

import math
from typing import Any, ClassVar, Final, Iterator


def _same(a: object, b: object) -> bool:
    """Field equality for messages: NaN (a field not carried) equals NaN, nested records compare by value."""
    if a == b:
        return True
    return isinstance(a, float) and isinstance(b, float) and a != a and b != b


class Record:
    """Value semantics for a message: its fields in declaration order (``_fields``), equality (NaN, the
    value of a field not carried, equal to NaN) and hash over them, iteration (so ``seq, t, ... = cmd``
    unpacks), ``_replace`` and ``_asdict``."""

    __slots__ = ()
    _fields: ClassVar[tuple[str, ...]] = ()

    def _values(self) -> tuple:
        return tuple([getattr(self, f) for f in self._fields])

    def __eq__(self, other: object) -> bool:
        if type(other) is not type(self):
            return NotImplemented
        mine, theirs = self._values(), getattr(other, "_values")()
        return all(_same(a, b) for a, b in zip(mine, theirs))

    def __ne__(self, other: object) -> bool:
        eq = self.__eq__(other)
        return eq if eq is NotImplemented else not eq

    def __hash__(self) -> int:  # NaN hashes alike, as it compares alike
        return hash(tuple([None if isinstance(v, float) and v != v else v for v in self._values()]))

    def __iter__(self) -> Iterator[Any]:
        return iter(self._values())

    def __len__(self) -> int:
        return len(self._fields)

    def __getitem__(self, i: int) -> Any:
        return self._values()[i]

    def __repr__(self) -> str:
        return f"{type(self).__name__}({', '.join(f'{f}={getattr(self, f)!r}' for f in self._fields)})"

    def _asdict(self) -> dict[str, Any]:
        return {f: getattr(self, f) for f in self._fields}

    def _replace(self, **changes: Any) -> Any:
        values = self._asdict()
        for k in changes:
            if k not in values:
                raise ValueError(f"{type(self).__name__} has no field {k!r}")
        values.update(changes)
        return type(self)(**values)

    def __reduce__(self) -> tuple:
        return type(self), self._values()


class Command(Record):
    """Master to slave, once per master tick."""

    _fields = ("seq", "send_time_s", "current_a", "model_position_m", "model_velocity_m_per_s",
                 "reference_position_m", "reference_velocity_m_per_s")

    def __init__(self, seq: int, send_time_s: float, current_a: float, model_position_m: float,
                 model_velocity_m_per_s: float, reference_position_m: float, reference_velocity_m_per_s: float):
        self.seq = seq  # master tick
        self.send_time_s = send_time_s  # master clock at send
        self.current_a = current_a  # i_c, the command current (nominal units)
        self.model_position_m = model_position_m  # master's nominal model q_n at this tick, before i_c is applied
        self.model_velocity_m_per_s = model_velocity_m_per_s
        self.reference_position_m = reference_position_m  # x_master(seq), for the slave-side tracking error
        self.reference_velocity_m_per_s = reference_velocity_m_per_s  # v_master(seq), to carry x_master across a lost command


class SlaveState(Record):
    """Slave to master, once per slave tick."""

    _fields = ("seq", "send_time_s", "command_seq", "position_m", "velocity_m_per_s", "force_n")

    def __init__(self, seq: int, send_time_s: float, command_seq: int, position_m: float, velocity_m_per_s: float,
                 force_n: float = math.nan):
        self.seq = seq  # slave tick
        self.send_time_s = send_time_s
        self.command_seq = command_seq  # seq of the command in force this tick (-1 before the first)
        self.position_m = position_m  # encoder position
        self.velocity_m_per_s = velocity_m_per_s  # velocity estimate from the encoder
        self.force_n = force_n  # the slave's environment force estimate F^ (bilateral runs; NaN: none)


class CommandMessage(Record):
    _fields = ("n", "epoch", "ts", "command")

    def __init__(self, n: int, epoch: int, ts: float, command: Command):
        self.n = n  # publish number of the master (0, 1, 2, ... within its epoch)
        self.epoch = epoch  # the master process's epoch
        self.ts = ts  # sender's CLOCK_MONOTONIC at encode, s
        self.command = command


# The slave's supervisor state as carried by its state messages.
LATCH_ARMED: Final = 0
LATCH_ESTOP: Final = 1
LATCH_DISARMED: Final = 2
#: the latch store failed (slave/latch_file.py): the slave is stopped and refuses to arm; the e-stop is engaged
#: (3) or not (4), but a restart of the slave would not come up as it is now: "NOT persisted"
LATCH_ESTOP_UNSTORED: Final = 3
LATCH_UNSTORED: Final = 4
LATCH_NAMES: Final = {0: "armed", 1: "e-stop engaged", 2: "waiting to be re-armed",
                      3: "e-stop engaged, NOT persisted (the slave's latch store failed)",
                      4: "not armed: the slave's latch store failed (NOT persisted)"}


class StateMessage(Record):
    _fields = ("n", "epoch", "ts", "mode", "latch", "state")

    def __init__(self, n: int, epoch: int, ts: float, mode: int, latch: int, state: SlaveState):
        self.n = n
        self.epoch = epoch  # the slave process's epoch
        self.ts = ts
        self.mode = mode  # slave.node: 0 follow, 1 stop, 2 hold, 3 torque off
        self.latch = latch  # LATCH_ARMED, LATCH_ESTOP, LATCH_DISARMED, LATCH_ESTOP_UNSTORED or LATCH_UNSTORED
        self.state = state


class EnvironmentEstimate(Record):
    """The slave's environment model (slave/environment_estimator.py), as streamed to the master."""

    _fields = ("seq", "stiffness_n_per_m", "damping_n_s_per_m", "wall_position_m", "stiffness_std_n_per_m",
                 "damping_std_n_s_per_m", "wall_position_std_m", "residual_std_n", "samples", "valid", "converged")

    def __init__(self, seq: int, stiffness_n_per_m: float, damping_n_s_per_m: float, wall_position_m: float,
                 stiffness_std_n_per_m: float, damping_std_n_s_per_m: float, wall_position_std_m: float,
                 residual_std_n: float, samples: int, valid: bool, converged: bool):
        self.seq = seq  # slave tick of the estimate
        self.stiffness_n_per_m = stiffness_n_per_m
        self.damping_n_s_per_m = damping_n_s_per_m
        self.wall_position_m = wall_position_m
        self.stiffness_std_n_per_m = stiffness_std_n_per_m
        self.damping_std_n_s_per_m = damping_std_n_s_per_m
        self.wall_position_std_m = wall_position_std_m
        self.residual_std_n = residual_std_n
        self.samples = samples
        self.valid = valid
        self.converged = converged


class ModelMessage(Record):
    _fields = ("n", "epoch", "ts", "model")

    def __init__(self, n: int, epoch: int, ts: float, model: EnvironmentEstimate):
        self.n = n  # publish number of the slave's model stream (0, 1, ... within its epoch)
        self.epoch = epoch  # the slave process's epoch (the same as its states')
        self.ts = ts
        self.model = model


class OperatorSample(Record):
    """One input sample of the operator console (common/console/), as the master receives it on
    teleop/<id>/operator/input: the console's number n (its own order, from 0 within its epoch), the browser's
    event time (ms since the epoch, for latency only: the master's filter never uses it) and the target."""

    _fields = ("n", "epoch", "browser_time_ms", "target_m")

    def __init__(self, n: int, epoch: int, browser_time_ms: float, target_m: float):
        self.n = n
        self.epoch = epoch  # the console process's epoch
        self.browser_time_ms = browser_time_ms
        self.target_m = target_m

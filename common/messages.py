"""The two control messages of the link (Fig. 2): command forward, slave state backward.

They are plain named tuples so that the lockstep simulator passes them as they are; the
real-time transport encodes exactly these fields.
"""

from __future__ import annotations

from typing import NamedTuple


class Command(NamedTuple):
    """Master to slave, once per master tick."""

    seq: int  # master tick
    send_time_s: float  # master clock at send
    current_a: float  # i_c, the command current (nominal units)
    model_position_m: float  # master's nominal model q_n at this tick, before i_c is applied
    model_velocity_m_per_s: float
    reference_position_m: float  # x_master(seq), for the slave-side tracking error
    reference_velocity_m_per_s: float  # v_master(seq), to carry x_master across a lost command


class SlaveState(NamedTuple):
    """Slave to master, once per slave tick."""

    seq: int  # slave tick
    send_time_s: float
    command_seq: int  # seq of the command in force this tick (-1 before the first)
    position_m: float  # encoder position
    velocity_m_per_s: float  # velocity estimate from the encoder

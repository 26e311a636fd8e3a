"""The master takes the slave's environment models (master/supervisor.py): of the slave epoch followed, while its
states are trusted, and not made later than MODEL_LEAD_TICKS after the newest state accepted. One forged model,
of the slave's epoch and valid, made "at" tick 2^53 - 1, made the renderer (which orders models by the tick they
were made) refuse every genuine model after it: force feedback was off for the rest of the slave's run."""

from __future__ import annotations

import math

from common.messages import EnvironmentEstimate, ModelMessage, SlaveState, StateMessage
from common.scenarios import load_scenario
from master.feedback import FeedbackRenderer
from master.supervisor import MODEL_LEAD_TICKS, MasterSupervisor

SLAVE_EPOCH = 5


def _estimate(seq: int, k: float, wall_m: float) -> EnvironmentEstimate:
    return EnvironmentEstimate(seq, k, 10.0, wall_m, 1.0, 0.1, 1e-5, 0.01, 100, True, True)


def _run(forged_seq: int) -> tuple[MasterSupervisor, FeedbackRenderer]:
    s = load_scenario("bilateral-contact-sine")
    sup = MasterSupervisor(s)
    fb = sup.feedback = FeedbackRenderer(s.feedback, s.run.period_s)
    n = 0
    for k in range(400):
        sup.state(StateMessage(k, SLAVE_EPOCH, k * 1e-3, 0, 0, SlaveState(k, k * 1e-3, k - 1, 0.0, 0.0, 0.0)))
        if k == 100:
            sup.model(ModelMessage(n, SLAVE_EPOCH, 0.1, _estimate(forged_seq, 1.0, 0.5)))
            n += 1
        if k % 50 == 0 and k > 100:  # the genuine models, each made at the slave's tick of the newest state
            sup.model(ModelMessage(n, SLAVE_EPOCH, k * 1e-3, _estimate(k, 5000.0, 0.006)))
            n += 1
        sup.update(k, True, True)
        fb.step(0.0, 0.0)
    return sup, fb


def test_a_model_made_far_ahead_of_the_states_is_refused_and_the_genuine_ones_are_taken():
    sup, fb = _run((1 << 53) - 1)
    assert sup.counters.models_refused == 1
    assert fb._target is not None and fb._target[0] == 5000.0 and math.isclose(fb._target[2], 0.006)


def test_a_model_within_the_lead_is_taken():
    sup, fb = _run(100 + MODEL_LEAD_TICKS)  # ahead by states lost, within the bound: taken, then superseded
    assert sup.counters.models_refused == 0 and sup.counters.models == 6
    assert fb._target is not None and fb._target[0] == 5000.0

"""The slave's view of its environment in a bilateral run (master.kind = "device"; issue 12 items 2-3).

Per slave tick k, after the supervisor has chosen the current and the drive has been written:

    F^[k]      = ReactionForceObserver.step(x_enc[k], I[k], e_mf[k], u_smc[k])     (common/force_estimate.py)
                 I[k] the current the drive applies (0 while it is disabled)
    estimator  EnvironmentEstimator.step(F^, x, x', in_contact)                      (slave/environment_estimator.py)
    model      every estimator.model_period_s (on the tick a multiple of that many ticks, or the first one run
               after it: a gap may span it) the estimate, sent if valid

F^[k] rides on the state of tick k (SlaveState.force_n); the model goes on its own message
(common.messages.ModelMessage, key teleop/<id>/raw/model). After ticks not run (a stalled slave,
``periods`` > 1) the observer takes its differences over the uneven span; where the drive switched itself off
(``drive_fault``: the current over the gap is not known) it restarts them (common/force_estimate.py). The force
model is
the calibrated one (common/lab/calibration.py). Nothing here reads a clock or a socket: the slave
process and the lockstep simulator both run this object.
"""

from __future__ import annotations

from common.messages import EnvironmentEstimate
from common.params.bilateral import EstimatorParams
from slave.environment_estimator import EnvironmentEstimator
from common.force_estimate import ForceEstimate, ForceModel, ReactionForceObserver
from common.params.ticks import at_least_one_tick


class EnvironmentSensing:
    def __init__(self, p: EstimatorParams, period_s: float, force_model: ForceModel, initial_position_m: float):
        T = period_s
        self.force_model = force_model  # the calibrated model the observer runs on
        self.observer = ReactionForceObserver.from_params(force_model, p, T, initial_position_m)
        self.estimator = EnvironmentEstimator(p, T)
        self.model_ticks = at_least_one_tick(p.model_period_s, T)
        self.estimate: EnvironmentEstimate = self.estimator.estimate(-1)  # the latest, for telemetry
        self.force: ForceEstimate | None = None
        self.models_made = 0

    def update(self, tick: int, position_encoder_m: float, current_a: float, model_following_error_m: float,
               smc_current_a: float, periods: int = 1, drive_fault: bool = False) -> EnvironmentEstimate | None:
        """The tick's force estimate (``self.force``); returns the model when one is due and valid."""
        if drive_fault:
            self.observer.restart()
        fe = self.observer.step(position_encoder_m, current_a, model_following_error_m, smc_current_a, periods)
        self.force = fe
        self.estimator.step(fe.force_n, fe.position_m, fe.velocity_m_per_s, fe.in_contact)
        m = self.model_ticks
        if tick // m == (tick - periods) // m:  # no multiple of m in (tick - periods, tick]: none due
            return None
        self.estimate = est = self.estimator.estimate(tick)
        if not est.valid:
            return None
        self.models_made += 1
        return est

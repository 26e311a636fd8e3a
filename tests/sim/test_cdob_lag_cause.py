"""Why the lag compensation is not the default (docs/paper-notes.md, the CDOB's round-trip lag): the printed CDOB's
share of the tracking error is the reference's, not the slave's, so removing it removes it on every stage.

e_trk = (x_s - q_n[c]) + (q_n[c] - x_r[c]): the slave's departure from the model (its model-following error,
the virtual slave being re-anchored on q_n[c]) plus the master's model against the reference. With the printed
CDOB the second term is x_r (1 / H - 1), H = G + (1 - G) e^{-s D} (tests/unit/test_cdob_prefilter.py): a
shortfall and a lead fixed by the reference and the round trip. On a stage that lags its model the lead offsets
part of the lag; compensated, the model is on the reference and the slave's own error is all that is left.
"""

import numpy as np

from benchmarks.tracking_lag import MISMATCHED
from common.lab.lockstep import simulate
from conftest import scenario

WALL = MISMATCHED + ["environment.stiffness_n_per_m=50000.0"]


def _model_error(series) -> np.ndarray:
    """q_n[c] - x_r[c] at every window row's command c (the metrics window: from 1.1 s)."""
    c = series["command_seq"][1100:].astype(np.int64)
    return series["x_model"][c] - series["x_master"][c]


def test_the_printed_cdobs_model_error_is_the_references_on_every_stage():
    nominal = simulate(scenario("paper-contact-sine")).series
    wall = simulate(scenario("paper-contact-sine", *WALL)).series
    a, b = _model_error(nominal), _model_error(wall)
    # 104 um on each, the same to within 10 um although the second stage departs from the model by 428 um
    assert np.max(np.abs(a)) > 90e-6 and np.max(np.abs(b)) > 90e-6
    assert np.max(np.abs(a - b)) < 12e-6
    assert np.corrcoef(a, b)[0, 1] > 0.99


def test_compensated_the_model_is_on_the_reference_and_the_tracking_is_the_slaves():
    printed = simulate(scenario("paper-contact-sine", *WALL))
    comp = simulate(scenario("paper-contact-sine", *WALL, "cdob.lag_compensation=true"))
    assert np.max(np.abs(_model_error(comp.series))) < 25e-6
    m, p = comp.metrics, printed.metrics
    # the slave's departure is the same under either CDOB (428 and 434 um), its tracking is that departure
    # compensated (420 um) and that departure less the printed model's lead printed (344 um)
    assert abs(m.model_following_error_max_m - p.model_following_error_max_m) < 10e-6
    assert abs(m.tracking_error_max_m - m.model_following_error_max_m) < 25e-6
    assert p.tracking_error_max_m < p.model_following_error_max_m - 50e-6

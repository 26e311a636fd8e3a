"""teleop bench tracking_lag runs (its short form) and prints its table of printed vs compensated CDOB."""

import math

from benchmarks import tracking_lag


def test_tracking_lag_quick_prints_the_table(capsys):
    fig = tracking_lag.run(quick=True)
    out = capsys.readouterr().out
    assert fig["cases"] == 4 and fig["void"] == "none"
    assert sum(line.startswith("|") for line in out.splitlines()) == 1 + 1 + 4  # header, rule, a row a case
    for row in fig["rows"].values():
        for form in ("printed", "compensated", "gated"):
            assert all(math.isfinite(v) and v > 0 for v in row[form].values())
    # the compensated CDOB's gain on the paper's sine shows even in 4 s
    sine = fig["rows"]["paper-contact-sine"]
    assert sine["compensated"]["trk_max_um"] < 0.5 * sine["printed"]["trk_max_um"]
    # and its prediction of the slave (x_s when it played c against x^[c]) is the sharper one
    assert sine["compensated"]["pred_rms_um"] < 0.5 * sine["printed"]["pred_rms_um"]

"""The printed CDOB's round-trip lag as a filter on the model (docs/paper-notes.md, the CDOB's round-trip lag).

On a slave that follows its model, q_d = q_n(t - D), the printed estimate is

    x^ = G q_n + (1 - G) q_d = H q_n,    H = G + (1 - G) e^{-s D}

(sampled: G(z) = gamma / (1 - (1 - gamma) z^-1), e^{-s D} = z^-(D/T)). The PD holds x^ on the reference, so the
model runs at x_r / H: at 1 Hz, a 200 ms round trip and g_c = 500 rad/s, |H| = 1.012 with a lag of 0.49 deg, the
model 1.2 % short of the reference and 1.4 ms ahead of it, whatever the slave. The compensated form's H is 1.
"""

import cmath
import math

import numpy as np
import pytest

from master.cdob import CommunicationDisturbanceObserver

T = 1e-3
G_C = 500.0
D_TICKS = 200
OMEGA = 2 * math.pi * 1.0


def _h(omega: float) -> complex:
    gamma = G_C * T / (1 + G_C * T)
    z1 = cmath.exp(-1j * omega * T)
    g = gamma / (1 - (1 - gamma) * z1)
    return g + (1 - g) * z1 ** D_TICKS


def _response(cdob: CommunicationDisturbanceObserver, seconds: float = 4.0) -> complex:
    """Gain and phase of x^ against q_n = sin(omega t), the slave on the model a round trip late, fitted over the
    last two periods."""
    n = int(seconds / T)
    t = np.arange(n) * T
    q = np.sin(OMEGA * t)
    v = OMEGA * np.cos(OMEGA * t)
    x = np.empty(n)
    for k in range(n):
        cdob.record(k, q[k], v[k])
        kd = k - D_TICKS
        if kd >= 0:
            cdob.pair(kd)
        x[k] = cdob.update(q[k], v[k], q[kd] if kd >= 0 else 0.0, v[kd] if kd >= 0 else 0.0)[0]
    tail = slice(n - 2000, n)
    basis = np.column_stack([np.sin(OMEGA * t[tail]), np.cos(OMEGA * t[tail])])
    (a, b), *_ = np.linalg.lstsq(basis, x[tail], rcond=None)
    return complex(a, b)  # a sin + b cos = Im((a + j b) e^{j omega t}): the phasor against q_n


def test_the_printed_estimate_is_the_model_through_h():
    h = _response(CommunicationDisturbanceObserver(G_C, T))
    want = _h(OMEGA)
    assert abs(h - want) < 1e-6
    # 1.2 % above the model and 0.49 deg behind it: the PD puts the model 1.2 % short and 1.4 ms ahead
    assert abs(want) == pytest.approx(1.012, abs=0.001)
    assert math.degrees(cmath.phase(want)) == pytest.approx(-0.49, abs=0.02)
    lead_s = -cmath.phase(want) / OMEGA
    assert lead_s == pytest.approx(1.37e-3, abs=0.03e-3)


def test_the_compensated_estimate_is_the_model():
    comp = CommunicationDisturbanceObserver(G_C, T, lag_compensation=True, history_ticks=2 * D_TICKS)
    assert abs(_response(comp) - 1.0) < 1e-9


@pytest.mark.parametrize("hz", [0.5, 1.0, 1.3, 2.0])
def test_the_model_misses_the_reference_by_the_filtered_round_trip(hz):
    # |1 / H - 1|, the share of a reference component the printed CDOB's model misses, is |1 - G| |1 - e^{-j w D}|
    # to first order: (w / g_c) 2 sin(w D / 2). paper-contact-sine's 4 mm at 0.5 Hz and 3 mm at 1.3 Hz: 0.39 %
    # and 2.4 %, 16 and 72 um, the bulk of its printed tracking max (104 um; the rest is the PD's own lag)
    w = 2 * math.pi * hz
    miss = abs(1 / _h(w) - 1)
    assert miss == pytest.approx((w / G_C) * 2 * math.sin(w * D_TICKS * T / 2), rel=0.03)
    assert miss == pytest.approx({0.5: 0.0039, 1.0: 0.0148, 1.3: 0.0238, 2.0: 0.0471}[hz], rel=0.03)

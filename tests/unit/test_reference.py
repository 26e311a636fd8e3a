"""Reference generators: positions as defined, velocities their exact derivatives."""

import math

import pytest

from common.params.motion import ReferenceParams
from master.reference import make_reference


@pytest.mark.parametrize(
    "p",
    [
        ReferenceParams(),
        ReferenceParams(kind="chirp", f0_hz=0.2, f1_hz=3.0, chirp_duration_s=5.0),
    ],
)
def test_velocity_is_derivative_of_position(p):
    r = make_reference(p)
    h = 1e-6
    for t in (0.0, 0.37, 1.9, 4.2, 7.5):
        num = (r.position(t + h) - r.position(t - h)) / (2 * h) if t > 0 else (r.position(h) - r.position(0)) / h
        assert r.velocity(t) == pytest.approx(num, rel=1e-4, abs=1e-9)


def test_paper_sines_and_triangle():
    s = make_reference(ReferenceParams())
    t = 0.3
    assert s.position(t) == pytest.approx(
        0.003 + 0.004 * math.sin(2 * math.pi * 0.5 * t) + 0.003 * math.sin(2 * math.pi * 1.3 * t + 1.0))
    tri = make_reference(ReferenceParams(kind="triangle"))
    assert tri.position(0.0) == 0.0
    assert tri.position(1.0) == pytest.approx(0.010)
    assert tri.position(0.5) == pytest.approx(0.005)
    assert tri.position(1.5) == pytest.approx(0.005)
    assert tri.velocity(0.5) == pytest.approx(0.01) and tri.velocity(1.5) == pytest.approx(-0.01)


def test_step_and_csv(tmp_path):
    st = make_reference(ReferenceParams(kind="step", initial_m=0.0, final_m=0.002, step_time_s=0.5))
    assert st.position(0.49) == 0.0 and st.position(0.5) == 0.002 and st.velocity(0.7) == 0.0
    f = tmp_path / "trace.csv"
    f.write_text("time_s,position_m\n0,0\n1,0.01\n2,0.0\n")
    c = make_reference(ReferenceParams(kind="csv", csv_path=str(f)))
    assert c.position(0.5) == pytest.approx(0.005)
    assert c.velocity(0.5) == pytest.approx(0.01) and c.velocity(1.5) == pytest.approx(-0.01)
    assert c.position(5.0) == 0.0 and c.velocity(5.0) == 0.0


def test_sines_velocity_asked_again_is_the_value_there():
    """Sines keeps its last velocity: asked again at that instant it gives it, at any other instant the value
    there, bit for bit what a fresh generator gives."""
    p = ReferenceParams()
    r = make_reference(p)
    for t in (0.3, 0.3, 0.301, 0.3, 0.0, 0.0, 7.25):
        assert r.velocity(t) == make_reference(p).velocity(t)
    assert r.velocity(0.3) != r.velocity(0.301)

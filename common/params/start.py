"""Typed, frozen parameters of a run's start (issue 23, item 1): the aligned start of [start].

    [start]  aligned = true | false
             blend_speed_m_per_s, blend_acceleration_m_per_s2

A run begins with master and slave where they are. With ``aligned = true`` the trajectory the run
follows (the scripted master's reference, or the operator's intention on a master device) starts at
the measured position x0 and blends into the intended trajectory r(t) over a blend time T_b
(master/reference.AlignedStart):

    x(t) = r(t) + (x0 - r(t0)) (1 - s((t - t0) / T_b)),   s(u) = 10 u^3 - 15 u^4 + 6 u^5  (0 <= u <= 1)
    T_b  = max(15/8 |g| / v_b, sqrt(10/sqrt(3) |g| / a_b)),   g = x0 - r(t0)

so that the blend adds at most ``blend_speed_m_per_s`` (v_b) to the intended speed and at most
``blend_acceleration_m_per_s2`` (a_b) to the intended acceleration (15/8 and 10/sqrt(3) are the peaks
of s' and s''). A start already on the trajectory (g = 0) follows r(t) exactly. ``aligned = false``
starts on r(t) at once, whatever the gap: the device or the slave is yanked there.

Every built-in starts aligned. A bilateral one then makes an exploratory approach ([operator] approach) before the
sine: the sine's first crest into an unknown wall would be met before any news of the wall can reach the master
(docs/bilateral.md, Limitations).
"""

from __future__ import annotations

from dataclasses import dataclass

from common.params.schema import _f, _positive


@dataclass(frozen=True)
class StartParams:
    aligned: bool = _f(True)
    blend_speed_m_per_s: float = _f(0.02, _positive)
    blend_acceleration_m_per_s2: float = _f(0.1, _positive)

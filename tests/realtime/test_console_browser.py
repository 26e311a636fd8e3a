"""The operator console in a real browser (Debian's headless chromium, driven by selenium): a person's drag on the
page becomes the master's target, the slave follows it through the delayed link, the page's e-stop latches the
slave and its arm re-arms it, the page draws what it shows, and the recorded trace replays bit for bit (in the simulator, and by teleop replay on the
run's directory)."""

from __future__ import annotations

import io
import signal
import subprocess
import time

import numpy as np
import pytest

from common.lab.harness.processes import teleop_cmd
from common.lab.lockstep import simulate
from common.params import apply_overrides
from common.scenarios import load_scenario
from common.timeseries import read_series
from common.lab.runs import load_run
from common.lab.verdict import RELAY_LATE
from console_browser import headless_chromium, require_browser
from master.operator_trace import read_trace, samples_by_tick
from retry import judge, retry_if_doubtful

pytestmark = pytest.mark.realtime

SCEN = "paper-free-sine"
# The session ends by SIGINT once the page's steps are done; the duration only caps a hung one (under load the
# browser's start and the page's first "fine" can take tens of seconds, and a 40 s cap ended runs mid-test).
DURATION_S = 240.0
ATTEMPTS = 2  # by the shared rule (tests/retry.py): a session whose loops were not run on time is run again


def _wait(cond, timeout_s: float, what: str):
    t_end = time.monotonic() + timeout_s
    while time.monotonic() < t_end:
        got = cond()
        if got:
            return got
        time.sleep(0.05)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


def _status(driver) -> str:
    return driver.find_element("id", "status").text


def _colours_in_canvas(driver) -> int:
    from PIL import Image

    png = driver.get_screenshot_as_png()
    canvas = driver.find_element("id", "view")
    r = canvas.rect
    img = Image.open(io.BytesIO(png)).convert("RGB")
    box = img.crop((int(r["x"]), int(r["y"]), int(r["x"] + r["width"]), int(r["y"] + r["height"] * 0.55)))
    return len(set(box.get_flattened_data() if hasattr(box, "get_flattened_data") else box.getdata())), png


def _cursor_at(png: bytes, pad) -> float | None:
    """Where the pad's cursor is drawn in a screenshot, as a fraction of the pad's inner width: the mean column of
    its colour (console-draw.js CURSOR_COLOR, #f0b429) inside the pad's box; None where it is not drawn."""
    from PIL import Image

    r = pad.rect
    img = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=int)
    box = img[int(r["y"]) + 4:int(r["y"] + r["height"]) - 4, int(r["x"]):int(r["x"] + r["width"])]
    hit = np.all(np.abs(box - np.array([0xf0, 0xb4, 0x29])) <= 12, axis=2)
    cols = np.nonzero(hit.sum(axis=0) > 0.5 * box.shape[0])[0]
    if cols.size == 0:
        return None
    border = (r["width"] - pad.get_property("clientWidth")) / 2
    return float((cols.mean() + 0.5 - border) / pad.get_property("clientWidth"))


def _drag(driver, pad, frac_to: float, seconds: float, steps: int = 60) -> None:
    """From the pad's middle to ``frac_to`` of its width and back, each way over ``seconds``."""
    from selenium.webdriver.common.action_chains import ActionChains

    w = pad.rect["width"]
    dx = (frac_to - 0.5) * w
    per = int(seconds * 1000 / steps)
    chain = ActionChains(driver, duration=per)
    chain.move_to_element_with_offset(pad, 0, 0).click_and_hold()
    for i in range(1, steps + 1):
        chain.move_to_element_with_offset(pad, int(round(dx * i / steps)), 0)
    for i in range(steps - 1, -1, -1):
        chain.move_to_element_with_offset(pad, int(round(dx * i / steps)), 0)
    chain.release().perform()


def test_a_person_drags_the_pad_and_the_slave_follows_estop_and_arm_work(tmp_path):
    require_browser()
    retry_if_doubtful("console in a browser", ATTEMPTS, lambda attempt: _session(tmp_path / f"attempt-{attempt}"))


def _session(tmp_path):
    tmp_path.mkdir(parents=True)
    out, ready = tmp_path / "run", tmp_path / "console.url"
    console = subprocess.Popen(teleop_cmd("console", SCEN, "--duration", str(DURATION_S), "--out", str(out),
                                          "--ready-file", str(ready)),
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    driver = None
    try:
        url = _wait(lambda: ready.exists() and ready.read_text().strip(), 60.0, "the console's URL")
        driver = headless_chromium(tmp_path / "profile")
        driver.get(url)
        _wait(lambda: "link: fine" in _status(driver) and "slave: following" in _status(driver), 60.0,
              "the page saying the link and the slave are fine")
        pad = driver.find_element("id", "pad")
        time.sleep(1.0)
        k_drag = time.time()
        _drag(driver, pad, 0.8, 1.0, steps=30)
        time.sleep(1.5)  # the slave arrives, after the link's delay
        colours, png = _colours_in_canvas(driver)
        (tmp_path / "console.png").write_bytes(png)
        assert colours > 8, f"the plot area shows {colours} colours: blank"
        # the pad's cursor shows the target sent: back at 0 mm, where the drag ended
        safety = load_scenario(SCEN).safety
        u = _cursor_at(png, pad)
        want = (0.0 - safety.soft_min_m) / (safety.soft_max_m - safety.soft_min_m)
        assert u is not None and abs(u - want) < 0.01, (u, want)
        driver.find_element("id", "estop").click()
        _wait(lambda: "e-stop: ENGAGED" in _status(driver), 10.0, "the page showing the e-stop")
        _wait(lambda: "waiting" in _status(driver) or "holding" in _status(driver), 10.0, "the slave stopped")
        _wait(lambda: "(stopped by the e-stop)" in _status(driver), 10.0, "the page saying why the slave rests")
        t_estop = time.time()
        time.sleep(1.0)
        driver.find_element("id", "arm").click()
        _wait(lambda: "slave: following, armed" in _status(driver) and "e-stop: released" in _status(driver), 15.0,
              "the slave re-armed and following")
        t_armed = time.time()
        time.sleep(1.0)
    finally:
        if driver is not None:
            driver.quit()
        console.send_signal(signal.SIGINT)
        try:
            log, _ = console.communicate(timeout=60)
        except subprocess.TimeoutExpired:
            console.kill()
            log, _ = console.communicate()
        print(log[-3000:])
    assert console.returncode == 0, log[-3000:]
    m, meta = read_series(out / "master.parquet")
    s, _ = read_series(out / "slave.parquet")
    trace = read_trace(out / "operator-trace.csv")
    t0 = meta.get("t0_unix_s") if isinstance(meta, dict) else None
    # 1. the samples are the drag: from the middle (0 mm) to 80 % of the pad (+30 mm) and back, pixel by pixel
    xs = np.array([r[4] for r in trace])
    assert xs.max() == pytest.approx(0.03, abs=0.5e-3) and abs(xs[-1]) < 0.5e-3, (xs.min(), xs.max(), xs[-1])
    k_top = int(np.argmax(xs))
    assert np.all(np.diff(xs[:k_top + 1]) >= 0) and np.all(np.diff(xs[k_top:]) <= 0)
    # 2. the master's target is the filter of those samples: the simulator replays it bit for bit
    tick, target = np.asarray(m["tick"]).astype(int), np.asarray(m["target"])
    sc = apply_overrides(load_scenario(SCEN), [f"run.duration_s={int(tick.max()) + 1}e-3"])
    sim = np.asarray(simulate(sc, samples_by_tick(trace)).series["target"])[tick]
    assert target.tobytes() == sim.tobytes(), np.nanmax(np.abs(target - sim))
    # 3. and it is on the pointer: within 0.2 mm wherever the pointer has been still for 100 ms
    pointer, cur, since, last = np.full(tick.max() + 1, np.nan), np.nan, -1, np.nan
    still = np.zeros(tick.max() + 1, dtype=bool)
    by_tick = {}
    for r in trace:
        by_tick[r[0]] = r[4]
    for k in range(tick.max() + 1):
        if k in by_tick:
            if by_tick[k] != cur:
                since = k
            cur = by_tick[k]
        pointer[k] = cur
        still[k] = since >= 0 and k - since >= 100
    sel = still[tick]
    off = np.abs(target - pointer[tick])[sel]
    assert sel.sum() > 1000 and off.max() < 0.2e-3, f"target {off.max() * 1e3:.3f} mm off a still pointer"
    moving = ~sel & np.isfinite(pointer[tick])
    lag = np.abs(target - pointer[tick])[moving]
    # 4. the slave followed the master after the link's delay, within the demo's bounds
    follow = (np.asarray(s["mode"]) == 0) & (np.asarray(s["latch"]) == 0)
    trk = np.abs(np.asarray(s["x_master_delayed"]) - np.asarray(s["x_slave"]))[follow]
    assert np.ptp(np.asarray(s["x_slave"])[follow]) > 0.025  # it went to +30 mm and back
    # the demo's wide bound, judged with the run's timing: a slave or relay not run on time moves the maximum
    run = load_run(out)
    v = run.verdict()
    doubts = run.timing_doubts() + [w for w, c in v.causes if c.endswith(RELAY_LATE)]
    judge(np.nanmax(trk) < 1.5e-3, doubts, f"slave tracking max {np.nanmax(trk) * 1e6:.0f} um (bound 1500 um)")
    # 5. the page's e-stop latched the slave, its arm re-armed it
    latch = np.asarray(s["latch"])
    k_estop = int(np.argmax(latch == 1))
    assert np.any(latch == 1) and np.any(latch[k_estop:] == 0), "no e-stop, or no re-arm after it"
    sj = __import__("json").loads((out / "slave.json").read_text())
    ev = [e for e in sj["supervisor"]["events"] if e[1] in ("engage", "release", "arm")]
    assert [e[1] for e in ev][:3] == ["engage", "release", "arm"] and all(e[2] == "console" for e in ev[:3]), ev
    # 6. teleop replay finds the person's input in the run's directory and plays it again with the run's link and
    # stalls: the same samples, so the same target on every tick the master ran
    from common.lab.commands.replay import replay

    r, _, res = replay(out)
    assert r["operator_samples"] == len(trace), (r["operator_samples"], len(trace))
    again = np.asarray(res.series["target"])[tick]
    assert again.tobytes() == target.tobytes(), np.nanmax(np.abs(again - target))
    assert r["vs_sim"], r
    print(f"console: {len(trace)} samples, target {off.max() * 1e6:.0f} um off a still pointer, p99 "
          f"{np.percentile(lag, 99) * 1e6:.0f} um off a moving one (its newest sample), slave tracking max "
          f"{np.nanmax(trk) * 1e6:.0f} um; e-stop and arm from the page ({t_armed - t_estop:.1f} s apart); "
          f"drag started {k_drag:.1f}, {t0}")

"""What each pre-deadline spin of the 1 kHz loop buys: lateness against the CPU the spin costs, from one run.

The loop (common.rtloop.wait_until) sleeps until ``s`` before the deadline and spins for the rest. If the sleep
wakes ``L`` after it was asked to (the wake-up latency), the tick starts ``max(0, L - s)`` late and the loop
spins ``max(0, s - L)``. So one run of a bare loop with no spin (:class:`common.rtloop.RealTimeLoop`, set up as
the processes set themselves up: :func:`common.rtloop.tune_process`, SCHED_FIFO where allowed), whose
lateness is ``L`` tick by tick, gives for every spin ``s`` the lateness p50 / p99 / p99.9 and the spin's CPU
(mean spin time over the period, % of a core). A second run with the processes' default spin checks the model:
its measured lateness p99 and CPU beside the prediction for that spin (CPU measured = the no-spin run's CPU +
the predicted spin CPU, if the model holds).

The relay's scheduler waits for each departure the same way (time.sleep, then a spin): its departure error
is that lateness, and its spin CPU the table's figure per thousand waits a second. A check run at the relay's
default spin too.

Each run is a child process (its FIFO policy and latency request end with it). Ticks delayed by more than a
period (the VM not run, a skip) are left out of the lateness figures of both: no spin changes them.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

NAME = "spin_choice"
DESCRIPTION = "the loop's pre-deadline spin: lateness p50/p99 and spin CPU for each spin, from one no-spin run"
SPINS_US = (0, 10, 20, 30, 50, 75, 100, 150, 200)


def loop_run(seconds: float, spin_s: float) -> dict:
    """A bare 1 kHz loop with ``spin_s`` in a child process: its per-tick lateness and its timing statistics."""
    code = ("import json, sys\n"
            "from common.rtloop import RealTimeLoop, tune_process\n"
            "tune_process()\n"
            f"loop = RealTimeLoop(1e-3, spin_s={spin_s!r})\n"
            f"st = loop.run(lambda k: None, ticks={int(seconds * 1000)})\n"
            "json.dump({'stats': st.to_dict(), 'late': loop.lateness_s().tolist()}, sys.stdout)\n")
    r = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                       cwd=Path(__file__).resolve().parents[1])
    return json.loads(r.stdout)


def predicted(wake_latency_s, spin_s: float, period_s: float = 1e-3) -> dict:
    """Lateness and spin CPU at ``spin_s`` from the wake-up latencies of a no-spin run (within one period)."""
    import numpy as np

    L = np.asarray(wake_latency_s, dtype=float)
    L = L[L <= period_s]
    late = np.maximum(0.0, L - spin_s)
    spin = np.maximum(0.0, spin_s - L)
    return {"lateness_p50_us": float(np.percentile(late, 50)) * 1e6,
            "lateness_p99_us": float(np.percentile(late, 99)) * 1e6,
            "lateness_p999_us": float(np.percentile(late, 99.9)) * 1e6,
            "spin_cpu_percent": 100.0 * float(spin.mean()) / period_s}


def _check(seconds: float, base: dict, spin_us: float) -> dict:
    """A run at ``spin_us`` beside what the no-spin run predicts for it."""
    import numpy as np

    run = loop_run(seconds, spin_us * 1e-6)
    late = np.asarray(run["late"], dtype=float)
    late = late[late <= 1e-3]
    pred = predicted(base["late"], spin_us * 1e-6)
    return {"spin_us": spin_us, "measured_lateness_p99_us": float(np.percentile(late, 99)) * 1e6,
            "predicted_lateness_p99_us": pred["lateness_p99_us"], "measured_cpu_percent": run["stats"]["cpu_percent"],
            "predicted_cpu_percent": base["stats"]["cpu_percent"] + pred["spin_cpu_percent"]}


def run(quick: bool = False) -> dict:
    import numpy as np

    from common.transport.args import DEFAULT_RELAY_SPIN_US, DEFAULT_SPIN_US

    seconds = 10.0 if quick else 30.0
    base = loop_run(seconds, 0.0)
    return {"duration_s": seconds, "sched_fifo": base["stats"]["sched_fifo"],
            "no_spin": {"cpu_percent": base["stats"]["cpu_percent"], "skipped": base["stats"]["skipped"],
                        "wake_latency_p50_us": float(np.percentile(base["late"], 50)) * 1e6,
                        "wake_latency_p99_us": float(np.percentile(base["late"], 99)) * 1e6},
            "predicted": {f"spin_{s}us": predicted(base["late"], s * 1e-6) for s in SPINS_US},
            "check_loop_default": _check(seconds, base, DEFAULT_SPIN_US),
            "check_relay_default": _check(seconds, base, DEFAULT_RELAY_SPIN_US)}


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))

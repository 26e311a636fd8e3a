"""The machine's own timing floor: what a 1 kHz loop can get here with none of our code in it.

Two loops, each alone for the same duration, with the settings the processes use (SCHED_FIFO at
``TELEOP_RT_PRIORITY``, timer slack 1 ns, the CPU wake-up latency request of
:func:`common.rtloop.hold_cpu_latency`):

- ``c``: a C program (compiled here with the system's ``cc``/``gcc``) that sleeps with
  ``clock_nanosleep(TIMER_ABSTIME)`` to each deadline, with ``mlockall``;
- ``python``: :class:`common.rtloop.RealTimeLoop` with an empty body (sleep-then-spin).

Reported: wake-up lateness p50 / p99 / p99.9 / max, the share of ticks more than 200 us and more than
1 ms late, and for the Python loop its skipped ticks and skip events. A stall of the whole VM
(the hypervisor not running the vCPU) shows up in both at the same rate: it is the floor under the
runtime's "overruns <= 0.1 %" target, which no process on this machine can beat.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

NAME = "platform_floor"
DESCRIPTION = "a lone 1 kHz loop in C and in Python (no Zenoh, nothing of ours): the machine's lateness floor"

C_SOURCE = r"""
#define _GNU_SOURCE
#include <fcntl.h>
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <sys/mman.h>
#include <sys/prctl.h>
#include <time.h>
#include <unistd.h>
int main(int argc, char **argv) {
    int n = atoi(argv[1]), prio = atoi(argv[2]), lat_us = atoi(argv[3]);
    if (prio > 0) { struct sched_param p = {.sched_priority = prio}; sched_setscheduler(0, SCHED_FIFO, &p); }
    if (lat_us >= 0) { int fd = open("/dev/cpu_dma_latency", O_WRONLY); if (fd >= 0) { int32_t v = lat_us; if (write(fd, &v, 4) != 4) {} } }
    mlockall(MCL_CURRENT | MCL_FUTURE);
    prctl(PR_SET_TIMERSLACK, 1, 0, 0, 0);
    long *late = malloc(sizeof(long) * n);
    struct timespec now;
    clock_gettime(CLOCK_MONOTONIC, &now);
    long base = now.tv_sec * 1000000000L + now.tv_nsec + 1000000L;
    for (int k = 0; k < n; k++) {
        long dl = base + (long)k * 1000000L;
        struct timespec ts = {dl / 1000000000L, dl % 1000000000L};
        clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &ts, NULL);
        clock_gettime(CLOCK_MONOTONIC, &now);
        late[k] = now.tv_sec * 1000000000L + now.tv_nsec - dl;
    }
    for (int k = 0; k < n; k++) printf("%ld\n", late[k]);
    return 0;
}
"""


def _figures(late_s) -> dict:
    import numpy as np

    a = np.asarray(late_s, dtype=float)
    return {"ticks": int(a.size), "lateness_p50_s": float(np.percentile(a, 50)),
            "lateness_p99_s": float(np.percentile(a, 99)), "lateness_p999_s": float(np.percentile(a, 99.9)),
            "lateness_max_s": float(a.max()), "late_over_200us_percent": 100.0 * float(np.mean(a > 200e-6)),
            "late_over_1ms_percent": 100.0 * float(np.mean(a > 1e-3))}


def c_loop(seconds: float, priority: int, latency_us: int | None) -> dict:
    cc = shutil.which("cc") or shutil.which("gcc")
    if cc is None:
        return {"skipped": "no C compiler"}
    with tempfile.TemporaryDirectory(prefix="teleop-floor-") as d:
        src, exe = Path(d) / "loop.c", Path(d) / "loop"
        src.write_text(C_SOURCE)
        subprocess.run([cc, "-O2", "-o", str(exe), str(src)], check=True, capture_output=True)
        n = int(seconds * 1000)
        out = subprocess.run([str(exe), str(n), str(priority), str(-1 if latency_us is None else latency_us)],
                             check=True, capture_output=True, text=True).stdout
    return _figures([int(x) * 1e-9 for x in out.split()])


def python_loop(seconds: float) -> dict:
    """Run in a child process, so that its FIFO policy and latency request end with it."""
    code = ("import json, sys\n"
            "from common.rtloop import RealTimeLoop, tune_process\n"
            "tune_process()\n"
            "loop = RealTimeLoop(1e-3)\n"
            f"st = loop.run(lambda k: None, ticks={int(seconds * 1000)})\n"
            "json.dump({'stats': st.to_dict(), 'late': loop.lateness_s().tolist()}, sys.stdout)\n")
    r = subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, text=True,
                       cwd=Path(__file__).resolve().parents[1])
    d = json.loads(r.stdout)
    st = d["stats"]
    fig = _figures(d["late"])
    fig.update({"skipped": st["skipped"], "skip_events": st["skip_events"], "longest_skip": st["longest_skip"],
                "sched_fifo": st["sched_fifo"], "cpu_latency_held": st["cpu_latency_held"],
                "overrun_percent": 100.0 * (st["overruns"] + st["skipped"]) / max(st["ticks"] + st["skipped"], 1)})
    return fig


def run(quick: bool = False) -> dict:
    from common.rtloop import pm_qos_latency_us, rt_priority_from_env

    seconds = 15.0 if quick else 60.0
    prio, lat = rt_priority_from_env(), pm_qos_latency_us()
    return {"duration_s": seconds, "rt_priority": prio, "cpu_latency_us": lat,
            "c": c_loop(seconds, prio, lat), "python": python_loop(seconds)}


if __name__ == "__main__":
    print(json.dumps(run(quick="--quick" in sys.argv), indent=2))

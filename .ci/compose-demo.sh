#!/usr/bin/env bash
# The docker compose demo, run for real (called by .ci/run; runnable on its own as root):
#
#   1. Debian's docker.io (20.10), docker-compose (1.29) and debootstrap from apt;
#   2. a Docker engine started by hand (no systemd here): data, sockets and pid in a temp dir, no iptables,
#      no default bridge (--bridge=none: the compose network is a user-defined bridge);
#   3. the Dockerfile's base image made locally when no registry is reachable: debootstrap --variant=minbase of
#      the suite and mirror apt uses, with python3, python3-pip, python3-venv, ca-certificates and this
#      machine's CA bundle (PyPI may be reached through a TLS-intercepting proxy), `docker import`-ed as
#      python:3.11-slim;
#   4. the image built with --network=host (no default bridge to build on);
#   5. `docker-compose up`, waiting until every service is healthy (and certs has exited 0);
#   6. the demo left running COMPOSE_RUN_S seconds (default 30), then `docker-compose stop`;
#   7. the recorder's run directory copied out of the volume and `teleop report` on it: the control metrics
#      checked (a run, not void, of the scenario asked; model-following RMS < 1 mm; it pushed into the wall);
#   8. if that check failed on a run whose master or slave was not run on time (the verdict's timing rules,
#      common.lab.verdict.timing_doubts: without real-time scheduling the containers miss 1-10 % of their ticks on
#      2 cores), everything down and steps 5-7 once more; the second run decides. Inside the function
#      `set -e` does not act (it is called under ||): each step that can fail returns by itself.
#
# Settings: COMPOSE_RUN_S, TELEOP_PY (the python with this package, default .venv/bin/python),
# COMPOSE_KEEP=1 (keep the temp dir: logs, the copied runs).
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT=$PWD
T0=$(date +%s)
step() { echo "compose-demo [$(( $(date +%s) - T0 )) s]: $*"; }
RUN_S=${COMPOSE_RUN_S:-30}
PY=${TELEOP_PY:-$ROOT/.venv/bin/python}
PROJECT=teleopci

step "packages"
if ! command -v dockerd >/dev/null || ! command -v docker-compose >/dev/null || ! command -v debootstrap >/dev/null; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends docker.io docker-compose debootstrap \
        >/dev/null
fi
DOCKER=/usr/bin/docker  # Debian's CLI, the daemon's version; the first docker on PATH may be another one
export DOCKER_BUILDKIT=0 COMPOSE_DOCKER_CLI_BUILD=0

W=$(mktemp -d /tmp/teleop-compose.XXXXXX)
export DOCKER_HOST="unix://$W/docker.sock"
# Real-time loops in the containers: on a kernel with RT group scheduling (cgroup v1's cpu.rt_runtime_us) the
# engine is given a real-time budget and the override runs the loops and the router under SCHED_FIFO within it
# (docker-compose.rt-group.yml); elsewhere the default file (CFS weights only).
RT_FILES=() ENGINE_RT=()
if [ "${COMPOSE_RT:-1}" = 1 ] && [ -f /sys/fs/cgroup/cpu/cpu.rt_runtime_us ]; then
    RT_FILES=(-f "$ROOT/docker-compose.rt-group.yml") ENGINE_RT=(--cpu-rt-runtime=950000)
fi
compose() { docker-compose -p "$PROJECT" -f "$ROOT/docker-compose.yml" "${RT_FILES[@]}" "$@"; }
DPID=
cleanup() {
    rc=$?
    set +e
    if [ -n "$DPID" ]; then
        if [ "$rc" != 0 ]; then
            compose ps; compose logs --no-color --tail 40
            echo "--- dockerd log (tail)"; tail -20 "$W/dockerd.log"
        fi
        compose down -v --timeout 20 >/dev/null 2>&1
        kill "$DPID"; wait "$DPID" 2>/dev/null
    fi
    grep " $W/" /proc/mounts | awk '{print $2}' | sort -r | xargs -r umount -l 2>/dev/null
    if [ "${COMPOSE_KEEP:-0}" = 1 ]; then echo "compose-demo: kept $W"; else rm -rf "$W"; fi
    exit "$rc"
}
trap cleanup EXIT

step "engine: dockerd in $W"
dockerd --data-root "$W/data" --exec-root "$W/exec" --pidfile "$W/dockerd.pid" -H "$DOCKER_HOST" \
    --iptables=false --ip-forward=false --ip-masq=false --bridge=none --storage-driver=overlay2 "${ENGINE_RT[@]}" \
    >"$W/dockerd.log" 2>&1 &
DPID=$!
for _ in $(seq 120); do $DOCKER info >/dev/null 2>&1 && break; sleep 0.5; done
$DOCKER info --format 'engine {{.ServerVersion}}, storage {{.Driver}}, cgroup {{.CgroupVersion}}'
if [ ${#RT_FILES[@]} -gt 0 ]; then step "real-time loops: docker-compose.rt-group.yml, engine ${ENGINE_RT[*]}"
else step "no real-time loops (no RT group scheduling here, or COMPOSE_RT=0): CFS weights only"; fi

BASE=$(sed -n 's/^FROM \([^ ]*\).*/\1/p' Dockerfile | head -1)
if ! $DOCKER image inspect "$BASE" >/dev/null 2>&1 && ! { [ "${COMPOSE_PULL:-0}" = 1 ] && $DOCKER pull "$BASE"; }; then
    SUITE=$(. /etc/os-release && echo "$VERSION_CODENAME")
    MIRROR=$(grep -h -m1 -E '^URIs:' /etc/apt/sources.list.d/*.sources 2>/dev/null | awk '{print $2}' | head -1)
    [ -n "$MIRROR" ] || MIRROR=$(awk '$1 == "deb" {print $2; exit}' /etc/apt/sources.list 2>/dev/null)
    MIRROR=${MIRROR:-http://deb.debian.org/debian}
    step "base image $BASE: debootstrap $SUITE from $MIRROR"
    debootstrap --variant=minbase --include=python3,python3-pip,python3-venv,ca-certificates \
        "$SUITE" "$W/rootfs" "$MIRROR" >"$W/debootstrap.log" 2>&1 || { tail -20 "$W/debootstrap.log"; exit 1; }
    cp /etc/ssl/certs/ca-certificates.crt "$W/rootfs/etc/ssl/certs/ca-certificates.crt"
    printf '[global]\ncert = /etc/ssl/certs/ca-certificates.crt\n' >"$W/rootfs/etc/pip.conf"
    tar -C "$W/rootfs" -c . | $DOCKER import - "$BASE" >/dev/null
    rm -rf "$W/rootfs"
fi

step "build teleop-mfc:latest"
$DOCKER build --network=host -q -t teleop-mfc:latest . >/dev/null
$DOCKER run --rm teleop-mfc:latest teleop --version

# Each service's CPU: "name=ns:t_ns" per service (its container's cgroup counter, v1 cpuacct or v2 cpu.stat,
# and the clock), then, from two such samples, the % of one core each used between them.
service_cpu_ns() {
    "$PY" - "$@" <<'EOF'
import glob, sys, time

for arg in sys.argv[1:]:
    name, _, cid = arg.partition("=")
    ns = None
    for path in glob.glob(f"/sys/fs/cgroup/cpuacct*/docker/{cid}*/cpuacct.usage"):
        ns = int(open(path).read())
    for path in glob.glob(f"/sys/fs/cgroup/**/*{cid}*/cpu.stat", recursive=True) if ns is None else ():
        usage = dict(line.split() for line in open(path))
        ns = int(usage["usage_usec"]) * 1000
    print(f"{name}={ns if ns is not None else -1}:{time.monotonic_ns()}")
EOF
}
service_cpu_report() {
    "$PY" - "$1" "$2" <<'EOF'
import sys

a = dict(x.split("=") for x in sys.argv[1].split())
b = dict(x.split("=") for x in sys.argv[2].split())
out = []
for name, v in b.items():
    n1, t1 = map(int, v.split(":"))
    n0, t0 = map(int, a.get(name, "-1:0").split(":"))
    out.append(f"{name} {100.0 * (n1 - n0) / (t1 - t0):.1f} %" if n0 >= 0 and n1 >= 0 else f"{name} -")
print("compose-demo: CPU over the run, % of one core: " + ", ".join(out))
EOF
}

# One run: up, healthy, RUN_S seconds, stop, the recording out of the volume, its report checked.
# Returns the check's status: 0 passed, 3 failed on a run whose loops were not run on time, else failed.
attempt() {
step "up"
compose up -d --no-build || return 1
services=$(compose config --services)
deadline=$(( $(date +%s) + 240 ))
while :; do
    waiting= ids=
    for s in $services; do
        id=$(compose ps -q "$s")
        [ "$s" = certs ] || ids="$ids $s=$id"
        if [ "$s" = certs ]; then
            st=$($DOCKER inspect -f '{{.State.Status}} {{.State.ExitCode}}' "$id")
            [ "$st" = "exited 0" ] || waiting="$waiting $s($st)"
        else
            st=$($DOCKER inspect -f '{{if .State.Health}}{{.State.Health.Status}}{{else}}{{.State.Status}}{{end}}' "$id")
            case "$st" in healthy|running) ;; *) waiting="$waiting $s($st)";; esac
        fi
    done
    [ -z "$waiting" ] && break
    [ "$(date +%s)" -lt "$deadline" ] || { echo "compose-demo: not healthy within 240 s:$waiting"; return 1; }
    sleep 2
done
step "all healthy: $(echo $services)"
compose ps

step "running for $RUN_S s"
cpu0=$(service_cpu_ns $ids)
sleep "$RUN_S"
cpu1=$(service_cpu_ns $ids)
service_cpu_report "$cpu0" "$cpu1"
compose logs --no-color viewer | grep -m1 "web viewer at" || true
step "stop"
compose stop --timeout 30 || return 1
compose logs --no-color recorder | tail -3
# The loops' own summaries (printed at exit): skipped ticks and whether they got SCHED_FIFO.
compose logs --no-color master slave >"$W/loops$1.log" 2>&1 || true
"$PY" - "$W/loops$1.log" "$1" <<'EOF'
import json, sys

for line in open(sys.argv[1], errors="replace"):
    _, _, text = line.partition("| ")
    try:
        doc = json.loads(text)
    except ValueError:
        continue
    if not isinstance(doc, dict):
        continue
    for role, v in doc.items():
        if role not in ("master", "slave") or not isinstance(v, dict) or "skipped" not in v or "ticks" not in v:
            continue
        run = v["ticks"] + v["skipped"]
        print(f"compose-demo: attempt {sys.argv[2]}: {role} skipped {v['skipped']} of {run} ticks "
              f"({100.0 * v['skipped'] / max(run, 1):.2f} %, bound 2 %), lateness p99 "
              f"{v['lateness_p99_s'] * 1e6:.1f} us, SCHED_FIFO {v.get('sched_fifo')}")
EOF

step "results out of the volume"
OUT="$W/out$1"; mkdir -p "$OUT"
$DOCKER cp "$(compose ps -q recorder)":/runs "$OUT/" || return 1
ls -l "$OUT/runs"
RUNDIR=$(ls -d "$OUT/runs"/*/ | head -1)
echo "compose-demo: run directory $(basename "$RUNDIR"): $(du -sk "$RUNDIR" | cut -f1) kB, $(ls "$RUNDIR/segments" | wc -l) segments"
"$PY" -m common.lab.cli report "$RUNDIR" --out "$OUT/report" --json >"$OUT/report.json" || return 1
"$PY" - "$OUT/report.json" "$RUN_S" "$RUNDIR" <<'EOF'
import json, math, sys

doc = json.loads(open(sys.argv[1]).read())
run_s = float(sys.argv[2])
m = {k: doc[k] for k in ("model_following_error_max_m", "model_following_error_rms_m", "tracking_error_max_m",
                         "tracking_error_rms_m", "contact_force_max_n", "window_start_s", "window_end_s")}
print("compose-demo: metrics", json.dumps(m))
print("compose-demo: warnings", json.dumps(doc["warnings"]))
problems = []
if doc["void"]:
    problems.append("void run")
if doc["kind"] != "recording" or (doc.get("resolved_scenario") or {}).get("name") != "paper-contact-sine":
    problems.append(f"not the recorder's run of paper-contact-sine: {doc['kind']}, {doc.get('resolved_scenario')}")
if not m["window_end_s"] - m["window_start_s"] > run_s / 2:
    problems.append(f"metrics window {m['window_end_s'] - m['window_start_s']:.1f} s, expected > {run_s / 2} s")
# The SMC at work over the real link: model-following RMS below 1 mm, where the uncompensated slave drifts by
# 3.1 mm RMS (teleop sim paper-contact-sine --no-smc, 40 s). Not the maximum: in containers without real-time
# scheduling on a busy VM the slave misses 3-5 % of its ticks, and a missed tick at speed costs a re-join spike
# of tens of um to mm (docs/realtime.md); the report's warnings say how doubtful the run was.
if not m["model_following_error_rms_m"] < 1e-3:
    problems.append(f"model-following RMS {m['model_following_error_rms_m']}")
if not m["contact_force_max_n"] > 10.0:
    problems.append(f"contact force {m['contact_force_max_n']} N: it did not push into the wall")
if problems:
    # A run in which master or slave was not run on time (the verdict's timing rules: over 1 % of ticks skipped,
    # a stall over 20 ms) has the machine's errors, and on a loaded 2-core VM a latched trip (seen: `speed`,
    # after the slave missed half its ticks for a second): exit 3, tried once more; otherwise a failure.
    from common.lab.runs import load_run

    doubts = load_run(sys.argv[3]).timing_doubts()
    print("compose-demo: FAILED: " + "; ".join(problems), file=sys.stderr)
    if doubts:
        print("compose-demo: the loops were not run on time: " + "; ".join(doubts), file=sys.stderr)
        sys.exit(3)
    sys.exit(1)
print("compose-demo: control metrics checked: model-following RMS %.1f um (max %.1f um), tracking RMS %.1f um "
      "(max %.1f um), contact %.1f N" % (m["model_following_error_rms_m"] * 1e6, m["model_following_error_max_m"] * 1e6,
                                         m["tracking_error_rms_m"] * 1e6, m["tracking_error_max_m"] * 1e6,
                                         m["contact_force_max_n"]))
EOF
}

rc=0
attempt 1 || rc=$?
if [ "$rc" = 3 ]; then
    step "the loops were not run on time in that run: down, and once more"
    compose down -v --timeout 20 >/dev/null 2>&1
    rc=0
    attempt 2 || rc=$?
fi
[ "$rc" = 0 ] || { echo "compose-demo: FAILED (status $rc)"; exit 1; }
step "done"

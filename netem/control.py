"""teleop netem set | status: the control client of a running relay (``netem.relay``).

    teleop netem set DIRECTION PROFILE_SPEC [--experiment ID] [--connect ENDPOINT]
    teleop netem status [--experiment ID] [--connect ENDPOINT] [--json]

``set`` sends ``{"direction": DIRECTION, "spec": PROFILE_SPEC}`` to the queryable
teleop/<id>/netem/control; DIRECTION is forward, backward or both, PROFILE_SPEC the one-line syntax of
:func:`netem.profile_spec.parse_profile_spec`, given as one (quoted) argument or as several words. The relay
validates it (a trace only by the name of one of the relay's traces: its shipped ones and those in its
``--trace-dir``; ``status`` lists them; a spec is at most 4096 bytes), swaps it in between two packets and
replies with the new active profile: its number, the index of its first packet and the instant
(the relay's CLOCK_MONOTONIC); a bad spec gets the validation error and changes nothing (exit
code 2). ``status`` queries teleop/<id>/netem/status and prints the active profiles and live
statistics. Both retry until ``--timeout`` while no relay answers (the Zenoh routes of a session
just opened take a moment to appear); a query that reached the relay is never sent twice.
"""

from __future__ import annotations

import argparse
import json
import shlex
import sys
import time

DIRECTION_WORDS = ("forward", "backward", "both")


def spec_from_words(words: list[str]) -> str:
    """The profile spec from the command-line words after DIRECTION: one argument as it is, several re-quoted."""
    return words[0] if len(words) == 1 else shlex.join(words)


def query(args: argparse.Namespace, key: str, payload: str | None) -> tuple[bool, str] | None:
    """(ok, reply text) of the first reply to a get on ``key``, or None if no relay answered within --timeout."""
    from common.transport.args import config_from_args

    import zenoh

    session = zenoh.open(config_from_args(args))
    try:
        deadline = time.monotonic() + max(0.1, args.timeout)
        while True:
            kw = {"payload": payload} if payload is not None else {}
            t0 = time.monotonic()
            for reply in session.get(key, timeout=max(3.0, args.timeout), **kw):
                if reply.ok is not None:
                    return True, reply.ok.payload.to_string()
                return False, reply.err.payload.to_string()
            # No reply. At once: no queryable is known yet (routes still coming up), nothing reached a relay,
            # so asking again is safe. After a while: a relay may have got it; do not send it twice.
            if time.monotonic() - t0 > 0.5 or time.monotonic() >= deadline:
                return None
            time.sleep(0.1)
    finally:
        session.close()


def _ms(x) -> str:
    return "-" if x is None or x != x else f"{x * 1e3:.3f} ms"


def format_status(st: dict) -> str:
    lines = [f"teleop netem status: experiment {st['experiment']}, scenario {st['scenario']}, "
             f"up {st['uptime_s']:.1f} s"]
    for name in ("forward", "backward"):
        d = st[name]
        lines.append(f"{name:9s} profile {d['profile']} (since {d['since_s']:.1f} s, from packet {d['first_index']}): "
                     f"{d['spec']}")
        lines.append(f"{'':9s} received {d['received']}  delivered {d['delivered']}  dropped {d['dropped']}  "
                     f"duplicated {d['duplicated']}  held {d['held']}")
        lines.append(f"{'':9s} last {d['window_packets']} packets: held delay mean {_ms(d.get('held_delay_mean_s'))}"
                     f"  p99 {_ms(d.get('held_delay_p99_s'))};  departure error p50 {_ms(d.get('error_p50_s'))}"
                     f"  p99 {_ms(d.get('error_p99_s'))}  max {_ms(d.get('error_max_s'))}")
    return "\n".join(lines)


def run_client(args: argparse.Namespace) -> int:
    from common.transport.keys import Keys

    verb = args.scenario
    where = f"teleop netem {verb}"
    # the default mode's identity: a live change of the profile is the operators' (the ACL's default: master)
    args._identity = "observer" if verb == "status" else "master"
    if verb == "status":
        if args.control_args:
            print(f"{where}: takes no arguments, got {args.control_args}", file=sys.stderr)
            return 2
        got = query(args, Keys(args.experiment).netem_status, None)
    else:
        if len(args.control_args) < 2 or args.control_args[0] not in DIRECTION_WORDS:
            print(f"{where}: usage: teleop netem set forward|backward|both PROFILE_SPEC "
                  f"(e.g. teleop netem set forward 'uniform base=100ms spread=20ms loss=1% seed=3')", file=sys.stderr)
            return 2
        req = {"direction": args.control_args[0], "spec": spec_from_words(args.control_args[1:])}
        from common.params.schema import ScenarioError
        from netem.limits import check_spec_size

        try:
            check_spec_size(req["spec"], where)
        except ScenarioError as e:
            print(str(e), file=sys.stderr)
            return 2
        got = query(args, Keys(args.experiment).netem_control, json.dumps(req))
    if got is None:
        print(f"{where}: no relay answered on teleop/{args.experiment}/netem/{'status' if verb == 'status' else 'control'}"
              f" within {args.timeout:g} s (is `teleop netem` running with --experiment {args.experiment}? "
              f"give --connect ENDPOINT of the relay or of the router"
              + ("; through a router with an access-control list only the operators (by default the master) may set: "
                 "a refused request goes unanswered like this)" if verb != "status" else ")"), file=sys.stderr)
        return 1
    ok, text = got
    if not ok:
        print(text, file=sys.stderr)
        return 2
    reply = json.loads(text)
    if args.json:
        print(json.dumps(reply, indent=2))
    elif verb == "status":
        print(format_status(reply))
    else:
        for a in reply["applied"]:
            print(f"{a['direction']}: profile {a['profile']} active from packet {a['first_index']} "
                  f"(relay clock {a['applied_at_s']:.6f} s): {a['spec']}")
    return 0

"""Who may publish what: the router's access-control list, and user/password dictionaries.

The ACL (zenoh 1.x ``access_control``, enforced by the router every process is a client of) is
``default_permission: "deny"`` plus these allow rules, all under ``teleop/<id>/`` (P below):

    everyone authenticated   declare subscribers and liveliness subscribers, liveliness queries on P/**;
                             receive (egress) puts and liveliness tokens on P/**
    master                   put P/raw/command (+ P/direct/command, the --also-direct probe)
    netem (the relay)        put P/command, P/state, P/model
    slave                    put P/raw/state, P/raw/model (the environment model of a bilateral run)
    each of the three        put P/telemetry/<role>; liveliness token P/alive/<role>
    console                  put P/operator/input (a person's target samples, `teleop console`)
    engage stations          put P/estop/engage/<own name> (emergency stop; default master, slave, viz, console)
    release stations         put P/estop/release/<own name> (default master)
    arm stations             put P/arm/<own name> (re-arm the slave; default master)
    operators                query P/netem/control (`teleop netem set`: a live change of the delay profile;
                             default master)
    netem                    declare the queryables P/netem/control and P/netem/status, reply on them
    everyone authenticated   query P/netem/status (`teleop netem status`)
    with ``direct``          also master: put P/command, slave: put P/state, P/model (runs without the relay)

Each station may put only on the latch keys that end in its own name, so the station a slave logs
(the key's last segment) is the identity the router authenticated. Nothing else is allowed: nobody
else puts on a command or state key, nobody declares another role's liveliness token, nothing outside P (another experiment id) passes, no queries, no deletes.
An identity is matched by its zenoh user name (``usernames``, with user/password authentication), by the
common name of its client certificate (``cert_common_names``, with mutual TLS), or by both at once
(``by="both"``: user name AND certificate). Identity names are the role names (``master``, ``slave``,
``netem``) unless renamed (``identities={"master": "alice"}``); any other authenticated identity
(e.g. ``viz``) may only read.

An ACL only means something if identities are authenticated: :func:`router_security` refuses to build
one without a user dictionary or mutual TLS.
"""

from __future__ import annotations

import json
import secrets
from pathlib import Path

ROLES = ("master", "slave", "netem")
ENGAGE_STATIONS = ("master", "slave", "viz", "console")
RELEASE_STATIONS = ("master",)
ARM_STATIONS = ("master",)
READ_MESSAGES = ("declare_subscriber", "declare_liveliness_subscriber", "liveliness_query")


def add_station_arguments(group, engage_default: str = ",".join(ENGAGE_STATIONS)) -> None:
    """--engage-stations, --release-stations, --arm-stations (comma-separated names) on an argparse group."""
    any_note = ", * = any" if engage_default == "*" else ""
    group.add_argument("--engage-stations", default=engage_default, metavar="NAMES",
                       help=f"stations that may engage the e-stop{any_note} (default: {engage_default})")
    group.add_argument("--release-stations", default=",".join(RELEASE_STATIONS), metavar="NAMES",
                       help=f"stations that may release the e-stop (default: {','.join(RELEASE_STATIONS)})")
    group.add_argument("--arm-stations", default=",".join(ARM_STATIONS), metavar="NAMES",
                       help=f"stations that may re-arm the slave (default: {','.join(ARM_STATIONS)})")


def station_names(text: str) -> list[str]:
    return [n.strip() for n in text.split(",") if n.strip()]


def role_keys(prefix: str, direct: bool = False) -> dict[str, list[str]]:
    """The keys each role may put (besides its telemetry)."""
    keys = {"master": [f"{prefix}/raw/command", f"{prefix}/direct/command"],
            "netem": [f"{prefix}/command", f"{prefix}/state", f"{prefix}/model"],
            "slave": [f"{prefix}/raw/state", f"{prefix}/raw/model"]}
    if direct:
        keys["master"].append(f"{prefix}/command")
        keys["slave"].extend((f"{prefix}/state", f"{prefix}/model"))
    return keys


def _subject(sid: str, name: str, by: str) -> dict:
    s: dict = {"id": sid}
    if by in ("username", "both"):
        s["usernames"] = [name]
    if by in ("cert", "both"):
        s["cert_common_names"] = [name]
    return s


def build_acl(experiment: str, by: str = "username", operators=("master",), identities: dict | None = None,
              direct: bool = False, engage_stations=ENGAGE_STATIONS, release_stations=RELEASE_STATIONS,
              arm_stations=ARM_STATIONS) -> dict:
    """The ``access_control`` object for ``teleop/<experiment>/``: see the module docstring."""
    if by not in ("username", "cert", "both"):
        raise ValueError(f"by={by!r}: username, cert or both")
    from common.transport.keys import check_experiment_id, Keys

    check_experiment_id(experiment)
    k = Keys(experiment)
    p = k.prefix
    ident = {r: r for r in ROLES}
    ident.update(identities or {})
    rules = [
        {"id": "read", "messages": list(READ_MESSAGES), "flows": ["ingress", "egress"], "permission": "allow",
         "key_exprs": [f"{p}/**"]},
        {"id": "deliver", "messages": ["put", "liveliness_token"], "flows": ["egress"], "permission": "allow",
         "key_exprs": [f"{p}/**"]},
    ]
    subjects = [{"id": "anyone"}]
    policies = [{"id": "anyone-reads", "rules": ["read", "deliver"], "subjects": ["anyone"]}]
    for role, keys in role_keys(p, direct).items():
        rules.append({"id": f"put-{role}", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
                      "key_exprs": keys + [k.telemetry(role)]})
        rules.append({"id": f"alive-{role}", "messages": ["liveliness_token"], "flows": ["ingress"],
                      "permission": "allow", "key_exprs": [k.alive(role)]})
        subjects.append(_subject(f"id-{role}", ident[role], by))
        policies.append({"id": f"{role}-publishes", "rules": [f"put-{role}", f"alive-{role}"],
                         "subjects": [f"id-{role}"]})
    # The operator console (common/console/): a person's target samples to a master run with --operator-input.
    rules.append({"id": "put-console", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
                  "key_exprs": [k.operator_input]})
    subjects.append(_subject("id-console", ident.get("console", "console"), by))
    policies.append({"id": "console-inputs", "rules": ["put-console"], "subjects": ["id-console"]})
    # The relay's queryables (netem.relay): netem/status for anyone, netem/control (a live change of the
    # delay profile, `teleop netem set`) for the operators only.
    control, status = f"{p}/netem/control", f"{p}/netem/status"
    rules += [
        {"id": "netem-queryables", "messages": ["declare_queryable", "reply"], "flows": ["ingress"],
         "permission": "allow", "key_exprs": [control, status]},
        {"id": "netem-routes", "messages": ["declare_queryable", "query", "reply"], "flows": ["egress"],
         "permission": "allow", "key_exprs": [control, status]},
        {"id": "query-status", "messages": ["query"], "flows": ["ingress"], "permission": "allow",
         "key_exprs": [status]},
    ]
    policies[0]["rules"] += ["netem-routes", "query-status"]
    next(pol for pol in policies if pol["id"] == "netem-publishes")["rules"].append("netem-queryables")
    ops = [o for o in operators if o]
    if ops:
        rules.append({"id": "query-control", "messages": ["query"], "flows": ["ingress"], "permission": "allow",
                      "key_exprs": [control]})
        for i, o in enumerate(ops):
            subjects.append(_subject(f"operator-{i}-{o}", o, by))
        policies.append({"id": "operators-control", "rules": ["query-control"],
                         "subjects": [f"operator-{i}-{o}" for i, o in enumerate(ops)]})
    # The safety latch: each station puts only on the keys that end in its own name (slave/latch.py logs
    # the key's last segment as the station), so the name logged is the identity authenticated here.
    rights: dict[str, list[str]] = {}
    for kind, names in (("engage", engage_stations), ("release", release_stations), ("arm", arm_stations)):
        for name in (n for n in names if n):
            rights.setdefault(name, []).append(k.latch(kind, name))
    for i, (name, latch_keys) in enumerate(sorted(rights.items())):
        rules.append({"id": f"latch-{name}", "messages": ["put"], "flows": ["ingress"], "permission": "allow",
                      "key_exprs": latch_keys})
        subjects.append(_subject(f"station-{i}-{name}", name, by))
        policies.append({"id": f"station-{name}-latch", "rules": [f"latch-{name}"], "subjects": [f"station-{i}-{name}"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects,
            "policies": policies}


def router_security(experiment: str, users_file: Path | None = None, mtls: bool = False, acl: bool = True,
                    by: str | None = None, operators=("master",), identities: dict | None = None,
                    direct: bool = False, engage_stations=ENGAGE_STATIONS, release_stations=RELEASE_STATIONS,
                    arm_stations=ARM_STATIONS) -> dict:
    """The router's json5 settings ({config path: value}) for authentication and the ACL.

    ``by`` defaults to "both" with a user dictionary and mutual TLS, "username" with the dictionary
    only, "cert" with mutual TLS only."""
    out: dict = {}
    if users_file is not None:
        f = Path(users_file)
        if not f.is_file():
            raise ValueError(f"{f}: no such user dictionary")
        out["transport/auth/usrpwd/dictionary_file"] = str(f.resolve())
    if acl:
        by = resolve_by(users_file, mtls, by)
        if by in ("username", "both") and users_file is None:
            raise ValueError("an ACL by user name needs --users FILE (a user:password dictionary)")
        if by in ("cert", "both") and not mtls:
            raise ValueError("an ACL by certificate common name needs --mtls (with --tls-ca/--tls-cert/--tls-key)")
        out["access_control"] = build_acl(experiment, by, operators, identities, direct, engage_stations,
                                          release_stations, arm_stations)
    return out


def resolve_by(users_file, mtls: bool, by: str | None = None) -> str:
    """The identity matching: ``by`` if given, else both / username / cert as available."""
    if by is not None:
        return by
    return "both" if users_file is not None and mtls else ("username" if users_file is not None else "cert")


def apply(conf, settings: dict) -> None:
    """Insert router_security()'s settings into a zenoh.Config."""
    for key, value in settings.items():
        conf.insert_json5(key, json.dumps(value))


def write_users(directory: Path, names, force: bool = False) -> dict[str, Path]:
    """Random passwords: DIR/users.txt (the router's user:password dictionary) and DIR/<name>.password
    (one per client host), all mode 0600. Existing names keep their passwords unless ``force``."""
    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    dic = d / "users.txt"
    known: dict[str, str] = {}
    if dic.exists() and not force:
        for ln in dic.read_text().splitlines():
            name, sep, pw = ln.strip().partition(":")
            if sep:
                known[name] = pw
    for n in names:
        if not n or ":" in n or any(c.isspace() for c in n):
            raise ValueError(f"user name {n!r}: non-empty, without ':' or spaces")
        known.setdefault(n, secrets.token_urlsafe(24))
    out = {"users": dic}
    _write_private(dic, "".join(f"{n}:{pw}\n" for n, pw in known.items()))
    for n in names:
        f = d / f"{n}.password"
        _write_private(f, known[n] + "\n")
        out[n] = f
    return out


def _write_private(path: Path, text: str) -> None:
    """Mode 0600 from the first byte, never through a symbolic link (common.safe_write)."""
    from common.safe_write import write_private

    write_private(path, text)

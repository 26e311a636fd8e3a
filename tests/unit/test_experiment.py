"""Experiment files: scenario tables + [network]; `teleop config check`; the example's command lines."""

import json
import tomllib
from pathlib import Path

import pytest

from common import deploy
from common.lab.cli import main
from common.experiment import load_experiment, parse_network, scenario_text
from common.params.schema import ScenarioError
from common.scenarios import load_scenario

ROOT = Path(__file__).resolve().parents[2]
EXAMPLE = ROOT / "examples" / "three-hosts.toml"


def test_example_resolves():
    exp = load_experiment(EXAMPLE)
    net = exp.network
    assert net.experiment == "three-hosts" and net.mode == "client"
    assert net.roles["router"].listen == ("tls/0.0.0.0:7447",)
    assert net.roles["slave"].connect == ("tls/10.77.1.1:7447",)
    assert net.roles["master"].connect == ("tls/10.77.2.1:7447",)
    assert net.tls is not None and net.tls.mtls and net.tls.acl and not net.plaintext  # secure by default
    # Its scenario is paper-contact-sine but for name and description.
    base = load_scenario("paper-contact-sine").to_dict()
    mine = exp.scenario.to_dict()
    for d in (base, mine):
        d.pop("name"), d.pop("description")
    assert mine == base


def test_scenario_part_is_loadable_and_equal(tmp_path):
    text = scenario_text(EXAMPLE)
    assert "[network" not in text and "router_endpoint" not in text
    f = tmp_path / "x.toml"
    f.write_text(text)
    assert load_scenario(str(f)) == load_experiment(EXAMPLE).scenario


def without_security_flags(argv: list[str]) -> list[str]:
    """argv without --tls-ca/--tls-cert/--tls-key FILE, --mtls, --acl (common.deploy does not write them yet)."""
    out, skip = [], False
    for a in argv:
        if skip:
            skip = False
        elif a in ("--tls-ca", "--tls-cert", "--tls-key"):
            skip = True
        elif a not in ("--mtls", "--acl"):
            out.append(a)
    return out


def test_example_commands_are_the_compose_ones():
    exp = load_experiment(EXAMPLE)
    for role in ("netem", "slave", "master"):
        s = deploy.Settings(scenario="S.toml", experiment="three-hosts", out="runs/three-hosts",
                            router_endpoint=exp.network.roles[role].connect[0])
        assert without_security_flags(exp.argv(role, "S.toml")) == deploy.argv(role, s)
    assert without_security_flags(exp.argv("router", "S.toml")) == deploy.argv(
        "router", deploy.Settings(experiment="three-hosts", router_listen="tls/0.0.0.0:7447"))


def test_example_security_flags():
    net = load_experiment(EXAMPLE).network
    assert net.flags("router")[-8:] == ["--tls-ca", "certs/ca.pem", "--tls-cert", "certs/router.pem", "--tls-key",
                                        "certs/router.key", "--mtls", "--acl"]
    assert net.flags("slave")[-7:] == ["--tls-ca", "certs/ca.pem", "--tls-cert", "certs/slave.pem", "--tls-key",
                                       "certs/slave.key", "--mtls"]


@pytest.mark.parametrize("table, message", [
    ({"router_endpoint": "tcp/10.0.0.1:7447"}, "network.router_endpoint: 'tcp/10.0.0.1:7447' is unencrypted"),
    ({"router_endpoint": "tcp/router:7447"}, "use tls/router:7447 with a [network.tls] table, or set network.plaintext"),
    ({"router_endpoint": "tls/10.0.0.1:7447"}, "needs a [network.tls] table"),
    ({"router_endpoint": "tls/10.0.0.1:7447", "tls": {"mtls": False}}, "network.tls.acl: the router's ACL"),
    ({"router_endpoint": "tls/10.0.0.1:7447", "tls": {"kee": "x"}}, "network.tls.kee: unknown key"),
    ({"router_endpoint": "tls/10.0.0.1:7447", "master": {"connect": ["tcp/10.0.0.1:7448"]}, "tls": {}},
     "network.master.connect: 'tcp/10.0.0.1:7448' is unencrypted"),
])
def test_plaintext_beyond_loopback_refused(table, message):
    with pytest.raises(ScenarioError) as e:
        parse_network(table)
    assert message in str(e.value)


def test_plaintext_on_loopback_or_by_opt_in():
    net = parse_network({"router_endpoint": "tcp/127.0.0.1:7447"})
    assert net.roles["router"].listen == ("tcp/127.0.0.1:7447",)  # a loopback router endpoint: loopback listening
    net = parse_network({"router_endpoint": "tcp/10.0.0.1:7447", "plaintext": True})
    assert net.flags("slave") == ["--experiment", "default", "--mode", "client", "--connect", "tcp/10.0.0.1:7447"]
    net = parse_network({"router_endpoint": "tls/10.0.0.1:7447", "tls": {"mtls": False, "acl": False}})
    assert net.roles["router"].listen == ("tls/0.0.0.0:7447",)
    assert "--mtls" not in net.flags("slave") and "--acl" not in net.flags("router")


def test_defaults_in_client_mode():
    net = parse_network({"router_endpoint": "tcp/192.168.1.10:7500", "plaintext": True}, default_experiment="e1")
    assert net.experiment == "e1"
    assert net.roles["router"].listen == ("tcp/0.0.0.0:7500",)
    for role in ("netem", "slave", "master"):
        assert net.roles[role].connect == ("tcp/192.168.1.10:7500",)
    assert net.flags("slave") == ["--experiment", "e1", "--mode", "client", "--connect", "tcp/192.168.1.10:7500"]


def test_peer_mode():
    net = parse_network({"mode": "peer", "plaintext": True, "netem": {"listen": ["tcp/10.0.0.1:7447"]},
                         "slave": {"connect": "tcp/10.0.0.1:7447"}, "master": {"connect": ["tcp/10.0.0.1:7447"]}})
    assert net.active_roles() == ("netem", "slave", "master")
    # a peer mesh has no router to enforce the ACL: it runs unauthenticated, explicitly (--open warns at start)
    assert net.flags("netem") == ["--experiment", "default", "--mode", "peer", "--listen", "tcp/10.0.0.1:7447", "--open"]


@pytest.mark.parametrize("table, message", [
    ({"router_endpoint": "tcp/h:1", "routr_endpoint": "x"}, "network.routr_endpoint: unknown key"),
    ({"router_endpoint": "tcp/h:1", "slave": {"conect": []}}, "network.slave.conect: unknown key (known in network.slave: connect, listen)"),
    ({}, "network.router_endpoint: required in mode 'client'"),
    ({"router_endpoint": "10.0.0.1:7447"}, "network.router_endpoint: '10.0.0.1:7447' is not a zenoh endpoint"),
    ({"router_endpoint": "tcp/10.0.0.1"}, "needs HOST:PORT"),
    ({"router_endpoint": "tcp/10.0.0.1:99999"}, "needs HOST:PORT"),
    ({"router_endpoint": "tcp/h:1", "mode": "mesh"}, "network.mode: must be one of"),
    ({"router_endpoint": "tcp/h:1", "experiment": "a/b"}, "network.experiment"),
    ({"router_endpoint": "tcp/h:1", "multicast": "no"}, "network.multicast: must be true or false"),
    ({"router_endpoint": "tcp/h:1", "master": {"connect": [7447]}}, "network.master.connect[0]: must be a string"),
    ({"router_endpoint": "tcp/h:1", "router": {"connect": ["tcp/h:2"]}}, "network.router.connect"),
    ({"mode": "peer", "slave": {}}, "network.netem: mode 'peer' needs"),
])
def test_bad_network_named(table, message):
    with pytest.raises(ScenarioError) as e:
        parse_network(table)
    assert message in str(e.value)


def test_bad_scenario_key_in_experiment_file(tmp_path):
    f = tmp_path / "bad.toml"
    f.write_text('[network]\nrouter_endpoint = "tcp/h:7447"\n[plant]\nmas_kg = 1.0\n')
    with pytest.raises(ScenarioError, match="bad.toml: unknown key plant.mas_kg"):
        load_experiment(f)


def test_inline_network_refused_for_scenario_part(tmp_path):
    f = tmp_path / "inline.toml"
    f.write_text('network = { router_endpoint = "tcp/h:7447", plaintext = true }\n[run]\nduration_s = 2.0\n')
    assert load_experiment(f).network.router_endpoint == "tcp/h:7447"
    with pytest.raises(ScenarioError, match="own table"):
        scenario_text(f)


def test_config_check_cli(tmp_path, capsys):
    scen = tmp_path / "scen.toml"
    assert main(["config", "check", str(EXAMPLE), "--write-scenario", str(scen)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["network"]["experiment"] == "three-hosts"
    assert out["scenario"]["delay"]["forward"]["base_s"] == 0.1
    assert out["commands"]["slave"].startswith(f"teleop slave {scen} --experiment three-hosts --mode client")
    assert tomllib.loads(scen.read_text())["name"] == "three-hosts"
    assert main(["config", "check", str(EXAMPLE), "--commands"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [ln.split()[1] for ln in lines] == ["router", "netem", "slave", "master"]


def test_config_check_plain_scenario_and_errors(tmp_path, capsys):
    f = tmp_path / "plain.toml"
    f.write_text("[run]\nduration_s = 3.0\n")
    assert main(["config", "check", str(f)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["network"] is None and out["scenario"]["run"]["duration_s"] == 3.0
    g = tmp_path / "bad.toml"
    g.write_text('[network]\nrouter_endpoint = "tcp/h:7447"\nlisten = []\n')
    assert main(["config", "check", str(g)]) == 2
    assert "network.listen: unknown key" in capsys.readouterr().err

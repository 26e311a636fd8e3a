"""Every subcommand's --help shows an example; teleop --version works."""

import subprocess
import sys

import pytest

from common.lab.cli import SUBCOMMANDS, build_parser, main


@pytest.mark.parametrize("name", sorted(SUBCOMMANDS))
def test_help_shows_example(name, capsys):
    with pytest.raises(SystemExit) as e:
        main([name, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    assert "Example:" in out, out
    assert f"teleop {name}" in out.split("Example:", 1)[1]


def test_config_check_help_shows_example(capsys):
    with pytest.raises(SystemExit):
        main(["config", "check", "--help"])
    assert "Example:" in capsys.readouterr().out


def test_top_level_help_and_version():
    r = subprocess.run([sys.executable, "-m", "common.lab.cli", "--version"], capture_output=True, text=True)
    assert r.returncode == 0 and r.stdout.startswith("teleop "), r
    assert "Example:" in build_parser().format_help()

"""The command lines as a user meets them: versions, help without internals, every repeat judged."""

from __future__ import annotations

from dataclasses import replace
from importlib.metadata import version

import pytest

from gateway.cli import main as fsgw
from hil_sim import runner
from hil_sim.cli import main as hil_sim

from .test_expectations import _result


@pytest.mark.parametrize("main, prog", [(fsgw, "fsgw"), (hil_sim, "hil-sim")])
def test_version(main, prog, capsys):
    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"{prog} {version('fsgw')}"


def test_help_lists_only_user_commands(capsys):
    with pytest.raises(SystemExit):
        hil_sim(["--help"])
    out = capsys.readouterr().out
    assert "_sim" not in out and "replay-study" in out


def test_log_levels_are_listed_and_checked(capsys):
    with pytest.raises(SystemExit) as exc:
        fsgw(["run", "--config", "x.toml", "--log-level", "loud"])
    assert exc.value.code == 2
    assert "debug" in capsys.readouterr().err


@pytest.mark.parametrize("order", [(True, False), (False, True)])
def test_every_repeat_is_judged(monkeypatch, order, capsys):
    """A collision in any of the repeats fails the command, not only in the last."""
    clean = _result("right", [])
    runs = iter([replace(clean, collision=c) for c in order])
    monkeypatch.setattr(runner, "run_scenario", lambda *a, **k: next(runs))
    assert hil_sim(["run", "cruise", "--repeat", "2"]) == 1
    clean_runs = iter([clean, clean])
    monkeypatch.setattr(runner, "run_scenario", lambda *a, **k: next(clean_runs))
    assert hil_sim(["run", "cruise", "--repeat", "2"]) == 0

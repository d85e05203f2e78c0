"""``fsgw demo`` (the README's main job) as a user runs it: the entry point that hil_sim registers, one
scenario closed-loop, its plot written, exit 0; an unmet expectation makes it exit 1."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

from gateway.cli import main


def test_fsgw_demo_runs_a_scenario_and_writes_its_plot(tmp_path, capsys):
    assert main(["demo", "cut-in", "--plot", str(tmp_path)]) == 0
    assert (tmp_path / "cut-in.png").stat().st_size > 10_000
    assert "cut-in" in capsys.readouterr().out


def test_fsgw_demo_exits_1_on_an_unmet_expectation(tmp_path, monkeypatch, capsys):
    import hil_sim.scenario as scenario

    real = scenario.load_scenario

    def strict(name):
        sc = real(name)
        sc.expect = dict(sc.expect, min_interventions=10**6)
        return sc

    monkeypatch.setattr(scenario, "load_scenario", strict)
    assert main(["demo", "cut-in", "--plot", str(tmp_path)]) == 1
    assert "expectation not met: cut-in: interventions" in capsys.readouterr().out


def test_the_installed_fsgw_lists_demo():
    exe = Path(sys.executable).with_name("fsgw")        # the script beside the interpreter of this venv
    assert exe.exists(), "the fsgw script is not installed (pip install -e .)"
    out = subprocess.run([str(exe), "--help"], capture_output=True, text=True, check=True).stdout
    assert "{demo," in out


def test_fsgw_demo_without_matplotlib_runs_and_says_so(tmp_path, monkeypatch, capsys):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec", lambda name, *a: None if name == "matplotlib" else real(name, *a))
    assert main(["demo", "cut-in", "--plot", str(tmp_path)]) == 0
    assert not (tmp_path / "cut-in.png").exists()
    assert "pip install 'fsgw[sim]'" in capsys.readouterr().err

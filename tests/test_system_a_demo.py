"""The main job ``demo beams``: in memory through the System A chain, and its exit code
follows its verdict (0 pass, EXIT_FAIL = 1 when the paper's figures are not met)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from core.cli.main import main
from core.io.fileio import read_table
from core.system_a import demo


def test_demo_passes_and_writes_its_record(tmp_path, capsys):
    out = tmp_path / "beams"
    assert main(["demo", "beams", "-o", str(out), "--no-session"]) == 0
    text = capsys.readouterr().out
    assert "PASS:" in text and "FAIL" not in text
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pass"] is True
    att = read_table(out / "attitude.csv", ["t", "pitch", "yaw", "roll"])
    assert len(att) == summary["samples"] == 1000
    assert np.all(np.abs(att["pitch"]) < 11)     # the ±10° sweep, degrees
    assert not (out / "session.h5").exists()
    # the demo's calibrations are the chain's, bit for bit (no CSV round trip)
    from core.system_a.chain import calibrate_simulated_walls
    from core.system_a.sim import simulate_beams
    cals = calibrate_simulated_walls(simulate_beams(0))
    for name, cal in cals.items():
        rec = json.loads((out / f"{name}_camera.json").read_text())
        assert rec["k1"] == cal.record["k1"]
        assert rec["tsai"]["f_px"] == cal.record["tsai"]["f_px"]


def test_demo_exits_non_zero_when_its_verdict_fails(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(demo, "LIMIT_SIGMA", 0.01)    # 1σ limit no real rig meets (arcmin)
    code = main(["demo", "beams", "-o", str(tmp_path / "beams"), "--no-session"])
    text = capsys.readouterr().out
    assert code == demo.EXIT_FAIL != 0
    assert "FAIL:" in text and "PASS" not in text
    assert json.loads((tmp_path / "beams" / "summary.json").read_text())["pass"] is False


def test_the_failed_verdict_exit_code_is_one_the_contract_allows(tmp_path, capsys, monkeypatch):
    """INTERFACES.md: exit 0 success, 2 bad input, 1 anything else; the installed
    script's process exit status (``app.cli.main_exit``) is 1 when the verdict fails."""
    import sys

    from app import cli

    monkeypatch.setattr(demo, "LIMIT_SIGMA", 0.01)
    monkeypatch.setattr(sys, "argv", ["posemeter", "demo", "beams", "-o",
                                      str(tmp_path / "beams"), "--no-session"])
    with pytest.raises(SystemExit) as exc:
        cli.main_exit()
    assert exc.value.code == 1
    err = capsys.readouterr().err
    assert "figures are not met" in err and "Traceback" not in err


def test_demo_imports_no_cli():
    """The demo is library code: it computes with the chain, not through CLI handlers."""
    import ast
    from pathlib import Path

    tree = ast.parse(Path(demo.__file__).read_text())
    mods = [n.module for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module]
    mods += [a.name for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names]
    assert not [m for m in mods if m.startswith("core.cli")]

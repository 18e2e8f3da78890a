"""Smoke tests of the scripts at tiny size."""

import json
import runpy
import sys
from pathlib import Path

SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


def _run(script, argv, capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", [str(script), *argv])
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as exc:
        assert exc.code in (0, None)
    return capsys.readouterr().out


def test_bench_script(capsys, monkeypatch, tmp_path):
    out = tmp_path / "b.json"
    _run(SCRIPTS / "bench.py", ["--radius", "4", "--samples", "2", "--device", "cpu", "--steps", "20",
                                "-o", str(out)], capsys, monkeypatch)
    result = json.loads(out.read_text())
    assert result["phases"]["intact"]["cell_steps_per_second"] > 0
    assert result["phases"]["cracked"]["damage"] >= 0.2
    assert result["copy_bandwidth"] > 0 and result["bytes_per_step_model"]["per_cell_step"] > 100


def test_bench_reference_script(capsys, monkeypatch):
    text = _run(SCRIPTS / "bench_reference.py", ["--radius", "4", "--repeats", "1", "--broken", "0.2"], capsys, monkeypatch)
    result = json.loads(text)
    assert result["cells"] > 20 and result["cell_steps_per_second"] > 0

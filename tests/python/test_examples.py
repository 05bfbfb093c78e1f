"""The runnable examples in `examples/` run as a user runs them (from an empty folder) and
do what they say: each prints its figures and writes its files, which are checked here."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

import primas
from primas_cli import primas_binary

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
NEEDS_PROGRAM = {"read_recording.py", "wand_from_recording.py"}


def run(name, folder):
    env = dict(os.environ)
    if name in NEEDS_PROGRAM:
        env["PRIMAS_BIN"] = primas_binary()
    r = subprocess.run(
        [sys.executable, str(EXAMPLES / name)], cwd=folder, env=env, capture_output=True, text=True, timeout=900
    )
    assert r.returncode == 0, f"{name}:\n{r.stdout}\n{r.stderr}"
    return r.stdout


def number_after(text, marker):
    return float(text.split(marker, 1)[1].split()[0])


def test_every_example_is_tested():
    examples = {p.name for p in EXAMPLES.glob("*.py") if p.name != "common.py"}
    tested = {"calibrate_plate.py", "triangulate.py", "plot_trajectories.py", "read_recording.py", "wand_from_recording.py"}
    assert examples == tested


def test_calibrate_plate(tmp_path):
    out = run("calibrate_plate.py", tmp_path)
    baseline, true = map(float, re.search(r"baseline ([\d.]+) m \(true ([\d.]+) m\)", out).groups())
    assert abs(baseline - true) < 1e-3 and "RMS per camera" in out, out
    cams = primas.load_cameras(tmp_path / "plate-cameras.json")
    assert len(cams) == 2 and abs(cams[0].K[0, 0] / 1400 - 1) < 0.005, cams[0].K


def test_triangulate(tmp_path):
    out = run("triangulate.py", tmp_path)
    line = lambda key: [float(v) for v in out.split(key)[1].split("[")[1].split("]")[0].split(",")]
    rms, predicted = line("RMS error per coordinate"), line("predicted")
    for r, p in zip(rms, predicted):
        assert 0.8 < r / p < 1.2, (rms, predicted)


def test_plot_trajectories(tmp_path):
    out = run("plot_trajectories.py", tmp_path)
    assert number_after(out, "frames; ") > 95.0, out
    png = tmp_path / "trajectories.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 20_000


def test_read_recording(tmp_path):
    out = run("read_recording.py", tmp_path)
    assert "/primas/centres: 200 messages" in out and "camera 5:" in out, out


def test_wand_from_recording(tmp_path):
    out = run("wand_from_recording.py", tmp_path)
    assert abs(number_after(out, "wand length ") - 500.0) < 0.5 and number_after(out, "wand score ") < 0.1, out
    assert len(primas.load_cameras(tmp_path / "wand-cameras.json")) == 6

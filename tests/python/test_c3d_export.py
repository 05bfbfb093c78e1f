"""`primas export --format c3d` read back by ezc3d, a C3D reader nobody here wrote."""

import csv
import json

import numpy as np
import pytest

from primas_cli import run_primas as run


def test_c3d_is_read_by_ezc3d(tmp_path):
    ezc3d = pytest.importorskip("ezc3d")
    run("simulate", "--scene", "walk", "--frames", "150", "--out", tmp_path / "walk.bin")
    run("record", "--input", tmp_path / "walk.bin", "--out", tmp_path / "walk.mcap")
    run("reconstruct", tmp_path / "walk.mcap", "--cameras", tmp_path / "walk.truth/true-cameras.json",
        "--out", tmp_path / "tracks.mcap")
    run("export", tmp_path / "tracks.mcap", "--format", "c3d", "--out", tmp_path / "walk.c3d")
    run("export", tmp_path / "tracks.mcap", "--format", "csv", "--out", tmp_path / "walk.csv")
    info = json.loads(run("info", "--json", tmp_path / "tracks.mcap"))

    c = ezc3d.c3d(str(tmp_path / "walk.c3d"))
    points = c["data"]["points"]  # (4, markers, frames), millimetres
    assert c["parameters"]["POINT"]["USED"]["value"][0] == info["tracks"]
    assert c["parameters"]["POINT"]["RATE"]["value"][0] == pytest.approx(100.0)
    assert c["header"]["points"]["frame_rate"] == pytest.approx(100.0)
    assert points.shape[1:] == (info["tracks"], 150)
    labels = c["parameters"]["POINT"]["LABELS"]["value"]
    assert c["parameters"]["POINT"]["UNITS"]["value"][0] == "mm"

    # Every CSV row (metres) is in the C3D (millimetres, float32) at its track and frame;
    # every other C3D sample is empty (NaN in ezc3d).
    column = {int(label[1:]): k for k, label in enumerate(labels)}
    seen = np.zeros(points.shape[1:], dtype=bool)
    with open(tmp_path / "walk.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == info["points"]
    for row in rows:
        k, frame = column[int(row["track"])], int(row["frame"])
        expected = np.array([float(row["x_m"]), float(row["y_m"]), float(row["z_m"])]) * 1000.0
        np.testing.assert_allclose(points[:3, k, frame], expected, atol=1e-3)
        seen[k, frame] = True
    assert np.isnan(points[0][~seen]).all()

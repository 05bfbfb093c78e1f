"""Fifteen real GoPro HERO10s (5.3K wide, OpenCV's rational lens model) calibrated from scratch
from ChArUco corners matched across them (pycalib's bundle-adjustment input, BAL format: 1,404
points, 6,560 observations, no board geometry): each point is one marker at an unknown
position, which is what `calibrate_single_marker` solves. Skips where the data are absent."""

import bz2
import json
import pathlib

import numpy as np
import pytest

import primas

DATA = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "pycalib-gopro15-ba"


def gopro_problem():
    if not (DATA / "kp.txt.bz2").exists():
        pytest.skip(f"{DATA} is not on this machine")
    lines = bz2.open(DATA / "kp.txt.bz2", "rt").read().split("\n")
    cameras, points, count = map(int, lines[0].split())
    rows = np.array([[float(v) for v in line.split()] for line in lines[1 : 1 + count]])
    observations = np.full((points, cameras, 2), np.nan)
    observations[rows[:, 1].astype(int), rows[:, 0].astype(int)] = rows[:, 2:4]
    intrinsics = json.loads((DATA / "gopro10-wide5.3k.json").read_text())
    k, d = np.array(intrinsics["K"][0]), np.array(intrinsics["d"][0])
    rig = [primas.Camera(5312, 2988, k, d, [0, 0, 0], [0, 0, 0], name=f"gopro{c}") for c in range(cameras)]
    return rig, observations


def overall_rms(result, observations):
    seen = np.isfinite(observations[:, :, 0]).sum(axis=0)
    return float(np.sqrt((seen * np.array(result.rms) ** 2).sum() / seen.sum()))


def test_fifteen_gopros_from_matched_corners():
    rig, observations = gopro_problem()
    assert np.isfinite(observations[:, :, 0]).sum() == 6560
    # The shared lens calibration held: exteriors only, as pycalib's first bundle adjustment.
    held = primas.calibrate_single_marker(rig, observations)
    rms = overall_rms(held, observations)
    print(f"15 GoPros, lens held: {rms:.3f} px over all observations, per camera {np.round(held.rms, 2)}")
    assert rms < 0.95, rms
    assert held.frames_used >= 1390 and len(held.outliers) < 0.02 * 6560
    assert not held.scale_known
    # One lens model for all fifteen, refined with them: pycalib's shared K, d. The rational
    # model's denominator held (refined with its numerator, both grow together, k1 and k4
    # past 1,000, the model's own degeneracy), the rest stays near pycalib's lens.
    shared = primas.calibrate_single_marker(rig, observations, interior_groups=[0] * 15, fixed=("k4", "k5", "k6"))
    rms_shared = overall_rms(shared, observations)
    lens = shared.cameras[0]
    print(f"15 GoPros, one shared lens refined: {rms_shared:.3f} px, K {lens.K[[0, 1, 0, 1], [0, 1, 2, 2]]}, d {lens.dist}")
    assert rms_shared < rms - 0.05
    assert all(np.array_equal(c.K, lens.K) and np.array_equal(c.dist, lens.dist) for c in shared.cameras)
    assert np.allclose(lens.dist[5:], rig[0].dist[5:], rtol=1e-12, atol=0), "a held coefficient moved"
    assert abs(lens.dist[0] - rig[0].dist[0]) < 0.5 and abs(lens.K[0, 0] - rig[0].K[0, 0]) < 30
    # The same rig either way, to the scale the start fixed (camera 1 at distance 1).
    centres = lambda r: np.array([c.centre for c in r.cameras])
    assert np.abs(centres(held) - centres(shared)).max() < 0.02

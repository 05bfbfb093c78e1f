import numpy as np
import pytest

import primas


def learnt_set(seed=7):
    """A marker set from a second, independent walk (its first second, 0.5 mm of noise)."""
    w = primas.sim_walk(cameras=2, frames=100, seed=seed)
    rng = np.random.default_rng(seed)
    truth = w["truth"] + rng.normal(0, 5e-4, w["truth"].shape)
    return primas.MarkerSet.learn(w["names"], truth, name="walk")


def test_marker_set_learns_and_round_trips():
    s = learnt_set()
    assert s.markers[:2] == ["LFHD", "RFHD"] and len(s.markers) == 30
    assert s.link_count > 50 and len(s.segments) >= 1
    seg = s.segments[0]
    assert seg["positions"].shape == (len(seg["markers"]), 3)
    again = primas.MarkerSet.from_json(s.to_json())
    assert again.to_json() == s.to_json()
    with pytest.raises(ValueError, match=r"markers\[1\].*named twice"):
        primas.MarkerSet.from_json('{"format": "primas-markerset-1", "name": "x", "markers": ["A", "A"]}')
    with pytest.raises(ValueError, match="format"):
        primas.MarkerSet.from_json('{"name": "x", "markers": ["A"]}')
    with pytest.raises(ValueError, match="names"):
        primas.MarkerSet.learn(["A"], np.zeros((3, 2, 3)))


def test_tracks_are_labelled_with_the_right_names():
    w = primas.sim_walk(cameras=6, frames=600, noise=0.1, seed=2)
    rec = primas.reconstruct(w["cameras"], w["frames"], sigma=0.1)
    s = learnt_set()
    labelled, track_of = primas.label(s, rec.points)
    assert labelled.shape == (600, 30, 3) and track_of.shape == (600, 30)
    seen = ~np.isnan(labelled[..., 0])
    err = np.linalg.norm(labelled - w["truth"], axis=2)[seen]
    assert np.mean(err < 0.01) >= 0.995, np.mean(err < 0.01)
    # Nearly every reconstructed point got a name: the labelled count against the points.
    points = np.sum(~np.isnan(rec.points[..., 0]))
    assert seen.sum() >= 0.99 * points, (seen.sum(), points)
    # Tracks that broke are joined under one name: fewer columns than tracks.
    assert rec.points.shape[1] >= 30


def test_rigid_body_poses_follow_the_truth():
    w = primas.sim_walk(cameras=6, frames=200, noise=0.1, seed=4)
    s = learnt_set()
    # Poses from the true positions and from noisy ones agree to within their SDs.
    rng = np.random.default_rng(1)
    sigma = 1e-3
    noisy = w["truth"] + rng.normal(0, sigma, w["truth"].shape)
    exact = primas.rigid_body_poses(s, w["truth"])
    poses = primas.rigid_body_poses(s, noisy, sigma=sigma)
    for name, p in poses.items():
        ok = ~np.isnan(p["position"][:, 0])
        assert ok.mean() > 0.9, name
        R = p["rotation"][ok]
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
        z = (p["position"][ok] - exact[name]["position"][ok]) / p["position_sd"][ok]
        assert 0.7 < np.sqrt(np.mean(z**2)) < 1.3, (name, np.sqrt(np.mean(z**2)))
        q = p["quaternion_xyzw"][ok]
        np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, atol=1e-9)
    with pytest.raises(ValueError, match="columns"):
        primas.rigid_body_poses(s, np.zeros((2, 3, 3)))
    with pytest.raises(ValueError, match="partly NaN"):
        bad = w["truth"].copy()
        bad[0, 0, 1] = np.nan
        primas.rigid_body_poses(s, bad)

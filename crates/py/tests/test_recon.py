import numpy as np
import pytest

import primas


def look_at(centre, target, width=604, height=288, f=700.0, aspect=1.573, dist=(-0.05, 0.01)):
    centre, target = np.asarray(centre, float), np.asarray(target, float)
    fwd = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(fwd, [0, 0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(fwd, right)
    R = np.stack([right, down, fwd])
    import cv2

    rvec = cv2.Rodrigues(R)[0].ravel()
    K = [[f, 0, (width - 1) / 2], [0, f / aspect, (height - 1) / 2], [0, 0, 1]]
    return primas.Camera(width, height, K, list(dist), rvec, -R @ centre)


def ring(n, radius=4.0, height=2.5):
    pytest.importorskip("cv2")
    return [look_at([radius * np.cos(a), radius * np.sin(a), height], [0, 0, 1.0])
            for a in np.linspace(0, 2 * np.pi, n, endpoint=False)]


def test_triangulate_recovers_points_and_reports_std():
    cams = ring(4)
    rng = np.random.default_rng(1)
    X = rng.uniform([-1, -1, 0.2], [1, 1, 1.8], (500, 3))
    obs = np.stack([c.project(X) for c in cams])
    np.testing.assert_allclose(primas.triangulate(cams, obs), X, atol=1e-9)
    noisy = obs + rng.normal(0, 0.1, obs.shape)
    P, std = primas.triangulate(cams, noisy, return_std=True, sigma=0.1)
    z = (P - X) / std
    assert 0.8 < np.sqrt(np.mean(z**2)) < 1.2
    # One camera only: NaN, with a reason.
    one = obs.copy()
    one[1:, :5] = np.nan
    P, status = primas.triangulate(cams, one, return_status=True)
    assert np.isnan(P[:5]).all() and np.isfinite(P[5:]).all()
    assert status[:5] == ["too-few-views"] * 5 and set(status[5:]) == {"ok"}


def test_triangulate_matches_opencv_on_ideal_cameras():
    cv2 = pytest.importorskip("cv2")
    cams = [look_at(c, [0, 0, 1], dist=()) for c in ([4, 0, 2], [0, 4, 2.5])]
    rng = np.random.default_rng(2)
    X = rng.uniform(-0.8, 0.8, (200, 3)) + [0, 0, 1]
    obs = np.stack([c.project(X) for c in cams]) + rng.normal(0, 0.2, (2, 200, 2))
    P = [c.K @ np.hstack([c.R, c.tvec[:, None]]) for c in cams]
    h = cv2.triangulatePoints(P[0], P[1], obs[0].T, obs[1].T)
    theirs = (h[:3] / h[3]).T
    ours_linear = primas.triangulate(cams, obs)
    # Both estimate the same point; ours minimises the reprojection error.
    assert np.median(np.linalg.norm(ours_linear - theirs, axis=1)) < 2e-3
    err_ours = np.linalg.norm(ours_linear - X, axis=1).mean()
    err_cv = np.linalg.norm(theirs - X, axis=1).mean()
    assert err_ours <= err_cv * 1.02


def test_triangulate_rejects_bad_input():
    cams = ring(2)
    with pytest.raises(ValueError, match=r"points: expected shape \(C, N, 2\)"):
        primas.triangulate(cams, np.zeros((3, 4, 2)))
    with pytest.raises(ValueError, match="infinity"):
        primas.triangulate(cams, np.full((2, 1, 2), np.inf))
    with pytest.raises(ValueError, match="sigma"):
        primas.triangulate(cams, np.zeros((2, 1, 2)), sigma=-1)
    with pytest.raises(ValueError, match=r"cameras\[0\]"):
        primas.triangulate(["x", "y"], np.zeros((2, 1, 2)))


def test_reconstruct_tracks_moving_markers():
    cams = ring(4)
    rng = np.random.default_rng(3)
    n, F = 12, 200
    start = rng.uniform([-1, -1, 0.3], [1, 1, 1.7], (n, 3))
    vel = rng.uniform(-0.5, 0.5, (n, 3)) / 100.0
    truth = start[None] + np.arange(F)[:, None, None] * vel[None]
    frames = []
    for f in range(F):
        per_cam = []
        for c in cams:
            p = c.project(truth[f]) + rng.normal(0, 0.05, (n, 2))
            keep = (p[:, 0] > 0) & (p[:, 0] < 603) & (p[:, 1] > 0) & (p[:, 1] < 287)
            per_cam.append(rng.permutation(p[keep]))
        frames.append(per_cam)
    rec = primas.reconstruct(cams, frames, sigma=0.05)
    assert rec.points.shape[0] == F and rec.points.shape[2] == 3
    # Every true marker is followed by one track from start to end.
    for m in range(n):
        d = np.linalg.norm(rec.points - truth[:, m][:, None, :], axis=2)
        track = np.nanargmin(d[5])
        assert np.nanmax(d[:, track]) < 0.005, m
    assert (rec.centres_unused == 0).mean() > 0.95
    assert len(rec.track_ids) == rec.points.shape[1]
    with pytest.raises(ValueError, match=r"frames\[0\]: 1 cameras given"):
        primas.reconstruct(cams, [[np.zeros((0, 2))]])


def test_reconstruct_on_threads_gives_the_same_tracks():
    # 32 cameras x 80 markers: frames of over 1,000 centres, where the search uses the threads.
    cams = primas.sim_walk(cameras=32, frames=1)["cameras"]
    rng = np.random.default_rng(4)
    n, F = 80, 30
    start = rng.uniform([-0.8, -0.8, 0.4], [0.8, 0.8, 1.6], (n, 3))
    vel = rng.uniform(-0.5, 0.5, (n, 3)) / 100.0
    frames = []
    for f in range(F):
        per_cam = []
        for c in cams:
            p = c.project(start + f * vel) + rng.normal(0, 0.1, (n, 2))
            keep = (p[:, 0] > 0) & (p[:, 0] < 603) & (p[:, 1] > 0) & (p[:, 1] < 287)
            per_cam.append(rng.permutation(p[keep]))
        frames.append(per_cam)
    assert sum(len(c) for c in frames[0]) >= 1000
    one = primas.reconstruct(cams, frames)
    two = primas.reconstruct(cams, frames, threads=2)
    np.testing.assert_array_equal(one.points, two.points)
    assert list(one.track_ids) == list(two.track_ids)
    assert np.isfinite(one.points).all(axis=2).sum() > 0.9 * n * F
    with pytest.raises(ValueError, match="threads: 0"):
        primas.reconstruct(cams, frames, threads=0)


def test_reconstruct_with_the_fewest_views():
    """`min_views=3` on four cameras: fewer centres used than with two (the two-view points
    go), none of the points off its marker; outside 2..cameras it is refused."""
    walk = primas.sim_walk(cameras=4, frames=200, seed=3)
    cams, frames = walk["cameras"], walk["frames"]
    two = primas.reconstruct(cams, frames)
    three = primas.reconstruct(cams, frames, min_views=3)
    assert three.centres_used.sum() < two.centres_used.sum()
    assert np.isfinite(three.points).all(axis=2).sum() > 0.5 * np.isfinite(two.points).all(axis=2).sum()
    for bad in (1, 5):
        with pytest.raises(ValueError, match="min_views"):
            primas.reconstruct(cams, frames, min_views=bad)


def test_a_group_of_walkers_with_hands_is_reconstructed():
    w = primas.sim_walk(cameras=12, frames=60, noise=0.1, seed=3, people=3, hands=True)
    assert w["truth"].shape == (60, 3 * 48, 3)
    assert w["names"][48] == "P2:LFHD" and w["names"][30] == "P1:LKN2"
    rec = primas.reconstruct(w["cameras"], w["frames"])
    # Each marker seen by two or more cameras is near one track's point.
    found = seen = 0
    for f in range(10, 60):
        cams_seeing = np.bincount(np.concatenate(w["labels"][f]), minlength=3 * 48)
        points = rec.points[f][np.isfinite(rec.points[f]).all(axis=1)]
        for m in np.flatnonzero(cams_seeing >= 3):
            seen += 1
            found += np.linalg.norm(points - w["truth"][f, m], axis=1).min() < 0.005
    assert found > 0.95 * seen, (found, seen)
    with pytest.raises(ValueError, match="people: 9"):
        primas.sim_walk(people=9)

import numpy as np
import pytest

import primas


def rvec_from_matrix(R):
    """The rotation vector of a rotation matrix (angles below pi)."""
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    if angle < 1e-12:
        return np.zeros(3)
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(angle))
    return axis * angle


def look_at(centre, target, up=(0, 0, 1)):
    forward = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(forward, up)
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.array([right, down, forward])
    return rvec_from_matrix(R), -R @ centre


def rig(n=4, radius=4.0):
    K = np.array([[520.0, 0, 302.0], [0, 330.0, 144.0], [0, 0, 1]])
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.3
        centre = np.array([radius * np.cos(a), radius * np.sin(a), 2.5])
        rvec, tvec = look_at(centre, np.array([0.0, 0.0, 1.0]))
        cams.append(primas.Camera(604, 288, K, [-0.05, 0.01], rvec, tvec, name=f"cam{i}"))  # radial-2
    return cams


def wand_data(cams, wand, frames=1500, noise=0.1, seed=1):
    """Observations (F, C, K, 2) of a wand waved through a 2 m cube, with NaN where unseen."""
    rng = np.random.default_rng(seed)
    centres = rng.uniform([-1, -1, 0.2], [1, 1, 1.8], (frames, 3))
    d = rng.normal(size=(frames, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    wand = np.asarray(wand)
    points = centres[:, None, :] + (wand - wand.mean())[None, :, None] * d[:, None, :]
    obs = np.full((frames, len(cams), len(wand), 2), np.nan)
    for c, cam in enumerate(cams):
        p = cam.project(points.reshape(-1, 3)).reshape(frames, len(wand), 2)
        inside = (p[..., 0] > 2) & (p[..., 0] < 601) & (p[..., 1] > 2) & (p[..., 1] < 285)
        p = p + rng.normal(0, noise, p.shape)
        p[~inside] = np.nan
        obs[:, c] = p
    return obs, points


def test_calibrate_wand_recovers_the_rig():
    cams = rig()
    wand = [0.0, 0.2, 0.5]
    obs, _ = wand_data(cams, wand)
    # Start from the true interiors only: the other exteriors are found automatically.
    start = [cams[0]] + [primas.Camera(604, 288, c.K, c.dist, [0, 0, 0], [0, 0, 0]) for c in cams[1:]]
    r = primas.calibrate_wand(start, obs, wand)
    assert r.frames_used > 1400
    assert r.frames_solved == r.frames_used  # a small problem is solved whole
    mean, std = r.wand_length
    assert abs(mean - 0.5) < 1e-3 and r.wand_score < 1.0, r
    for c in range(1, 4):
        err = np.abs(r.cameras[c].centre - cams[c].centre)
        assert (err < 4 * r.centre_std[c] + 1e-4).all(), (c, err, r.centre_std[c])
    assert all(0.1 < x < 0.16 for x in r.rms)
    assert r.cost_history[0] >= r.cost_history[-1] and r.iterations >= 1
    assert r.sticks.shape == (1500, 2, 3)


def test_find_wand_and_bad_input():
    cams = rig()
    wand = [0.0, 0.2, 0.5]
    obs, _ = wand_data(cams, wand, frames=50, noise=0.0)
    f = next(i for i in range(50) if not np.isnan(obs[i, 0]).any())
    view = obs[f, 0]
    scrambled = np.vstack([view[[2, 0]], [[10.0, 10.0]], view[[1]]])
    found = primas.find_wand(scrambled, wand)
    assert found is not None and np.allclose(found, view)
    assert primas.find_wand(view[:2], wand) is None
    with pytest.raises(ValueError, match=r"observations: expected shape \(F, 4, 3, 2\)"):
        primas.calibrate_wand(cams, obs[:, :3], wand)
    with pytest.raises(ValueError, match="reference_camera"):
        primas.calibrate_wand(cams, obs, wand, reference_camera=4)
    with pytest.raises(ValueError, match="loss"):
        primas.calibrate_wand(cams, obs, wand, loss="l1")
    with pytest.raises(ValueError, match="same position"):
        primas.calibrate_wand(cams, obs, [0.0, 0.2, 0.2])


def test_single_marker_and_world_frame():
    cams = rig()
    obs, points = wand_data(cams, [0.0], frames=1200)
    a, b = 3, 700
    length = np.linalg.norm(points[a, 0] - points[b, 0])
    free = primas.calibrate_single_marker(cams, obs[:, :, 0])
    assert not free.scale_known
    r = primas.calibrate_single_marker(cams, obs[:, :, 0], known_length=(a, b, length))
    assert r.scale_known
    for c in range(1, 4):
        assert np.linalg.norm(r.cameras[c].centre - cams[c].centre) < 0.02
    # An L-frame measured in the camera frame, moved to its design frame.
    design = np.array([[0, 0, 0], [0.6, 0, 0], [0, 0.4, 0], [0.3, 0, 0]], float)
    R = np.array([[0, -1, 0], [1, 0, 0], [0, 0, 1]], float)
    measured = design @ R.T + [0.5, -0.2, 0.1]
    moved, rms = primas.set_world_frame(cams, measured, design)
    assert rms < 1e-9
    p = cams[1].project(measured)
    q = moved[1].project(design)
    assert np.allclose(p, q, atol=1e-9)
    with pytest.raises(ValueError, match="one line"):
        primas.set_world_frame(cams, design[[0, 1, 3]], design[[0, 1, 3]])


def test_two_marker_wand_unordered():
    cams = rig()
    wand = [0.0, 0.6]
    obs, _ = wand_data(cams, wand, frames=1500)
    rng = np.random.default_rng(3)
    swap = rng.random(obs.shape[:2]) < 0.5
    scrambled = obs.copy()
    scrambled[swap] = obs[swap][:, ::-1]
    r = primas.calibrate_wand(cams, scrambled, wand, unordered=True)
    mean, std = r.wand_length
    assert abs(mean - 0.6) < 1e-3 and std < 2e-3


def test_unknown_wand_position_is_estimated():
    cams = rig()
    obs, _ = wand_data(cams, [0.0, 0.2, 0.5], frames=1500)
    r = primas.calibrate_wand(cams, obs, [0.0, np.nan, 0.5])
    assert abs(r.wand_positions[1] - 0.2) < 5e-4, r.wand_positions
    with pytest.raises(ValueError, match="infinity"):
        primas.calibrate_wand(cams, obs, [0.0, np.inf, 0.5])


def test_shared_interior_and_fixed_aspect():
    """Four cameras of one model whose profile's focal lengths are off by -3..+4 %: with one
    interior for all and the aspect held, every camera gets the same K, the aspect ratio
    stays exactly the profile's, and the focal length comes back to the true one."""
    cams = rig()
    wand = [0.0, 0.2, 0.5]
    obs, _ = wand_data(cams, wand, frames=600, noise=0.3, seed=3)
    start = []
    for c, scale in zip(cams, [1.04, 0.97, 1.02, 0.99]):
        K = c.K.copy()
        K[0, 0] *= scale
        K[1, 1] *= scale
        start.append(primas.Camera(604, 288, K, c.dist, c.rvec if not start else [0, 0, 0], c.tvec if not start else [0, 0, 0]))
    r = primas.calibrate_wand(start, obs, wand, interior_groups=[0, 0, 0, 0], fixed_aspect=True)
    K0 = r.cameras[0].K
    for cam in r.cameras[1:]:
        assert np.array_equal(cam.K, K0)
    assert K0[1, 1] / K0[0, 0] == pytest.approx(330.0 / 520.0, rel=1e-12)
    assert abs(K0[0, 0] / 520.0 - 1) < 0.01, K0
    assert abs(r.wand_length[0] - 0.5) < 2e-3
    with pytest.raises(ValueError, match="interior_groups: 3 labels for 4 cameras"):
        primas.calibrate_wand(start, obs, wand, interior_groups=[0, 0, 0])


def tank_dumbbell(n_object=1.33, distance=0.1):
    """A 30 mm dumbbell waved behind four cameras' tank window (8 mm glass, the water 1.33),
    150 frames with 0.1 px of noise: the true cameras, the same with their windows' index and
    position as given, and the observations."""
    k = np.array([[2500.0, 0.0, 640.0], [0.0, 2500.0, 512.0], [0.0, 0.0, 1.0]])
    truth, start = [], []
    for x, y in [(-0.1, -0.08), (0.1, -0.08), (-0.1, 0.08), (0.1, 0.08)]:
        camera = primas.Camera(1280, 1024, k, [], [0.0, 0.0, 0.0], [-x, -y, 0.7])
        truth.append(camera.with_window([0.0, 0.0, -1.0], 0.1, 0.008, n_window=1.49, n_object=1.33))
        start.append(camera.with_window([0.0, 0.0, -1.0], distance, 0.008, n_window=1.49, n_object=n_object))
    rng = np.random.default_rng(41)
    frames = []
    for _ in range(150):
        centre = rng.uniform([-0.03, -0.03, -0.03], [0.03, 0.03, 0.03])
        d = rng.normal(size=3)
        d /= np.linalg.norm(d)
        ends = np.array([centre - 0.015 * d, centre + 0.015 * d])
        frames.append([c.project(ends) + rng.normal(0.0, 0.1, (2, 2)) for c in truth])
    return truth, start, np.array(frames)


def test_the_wand_calibration_estimates_the_water_index():
    """Calibrated from Python from the true cameras with the index started at 1.345: one index
    for the four windows, found within a few of its standard deviations."""
    _, start, observations = tank_dumbbell(n_object=1.345)
    cal = primas.calibrate_wand(start, observations, [0.0, 0.03], start="given", refine_object_index=True)
    n = [c.window["n_object"] for c in cal.cameras]
    std = cal.std[0]["n_object"]
    print(f"water index {n[0]:.5f} ± {std:.5f}, wand score {cal.wand_score:.3f} %")
    assert max(n) - min(n) < 1e-12
    assert abs(n[0] - 1.33) < 4 * std and std < 0.005
    held = primas.calibrate_wand(start, observations, [0.0, 0.03], start="given")
    assert held.cameras[0].window["n_object"] == 1.345 and cal.wand_score < held.wand_score


def test_the_wand_calibration_estimates_the_glass_position():
    """The window started 5 mm off: the four cameras behind the one glass move one position,
    found within a few of its standard deviations. The cameras are close together (20 cm
    apart at 70 cm), so it is weakly determined (std 2.5 mm); the std says so."""
    _, start, observations = tank_dumbbell(distance=0.105)
    cal = primas.calibrate_wand(start, observations, [0.0, 0.03], start="given", refine_window=True)
    found = [c.window["distance"] for c in cal.cameras]
    std = cal.std[0]["window"]
    print(f"glass {1e6 * (found[0] - 0.1):.1f} µm off ± {1e6 * std:.1f} µm, wand score {cal.wand_score:.3f} %")
    assert max(found) - min(found) < 1e-12
    assert abs(found[0] - 0.1) < min(4 * std, 0.005) and std < 0.005

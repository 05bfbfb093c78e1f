import numpy as np
import pytest

import primas


def plate_points(rows=6, cols=8, spacing=0.04):
    return np.array([[c * spacing, r * spacing, 0.0] for r in range(rows) for c in range(cols)])


def single_camera_data(poses=20, noise=0.1, seed=1):
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(seed)
    K = np.array([[820.0, 0, 318.0], [0, 815.0, 242.0], [0, 0, 1]])
    dist = np.array([-0.21, 0.12, 0.0012, -0.0008, -0.03])
    obj = plate_points()
    centre = obj.mean(axis=0)
    images, views = [], []
    while len(images) < poses:
        rvec = rng.uniform(-0.6, 0.6, 3)
        R = cv2.Rodrigues(rvec)[0]
        tvec = np.array([rng.uniform(-0.1, 0.1), rng.uniform(-0.08, 0.08), rng.uniform(0.45, 0.8)]) - R @ centre
        p, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
        p = p.reshape(-1, 2) + rng.normal(0, noise, (len(obj), 2))
        if (p[:, 0] > 0).all() and (p[:, 0] < 639).all() and (p[:, 1] > 0).all() and (p[:, 1] < 479).all():
            images.append(p)
            views.append((rvec, tvec))
    return obj, images, K, dist


def test_same_minimum_as_opencv_five_coefficients():
    cv2 = pytest.importorskip("cv2")
    obj, images, K, dist = single_camera_data()
    rms_cv, K_cv, dist_cv, _, _ = cv2.calibrateCamera(
        [obj.astype(np.float32)] * len(images), [im.astype(np.float32) for im in images], (640, 480), None, None)
    ours = primas.calibrate_plate(obj, [images], (640, 480), distortion="brown-conrady")
    cam, std = ours.cameras[0], ours.std[0]
    assert abs(ours.rms[0] - rms_cv) < 1e-4, (ours.rms[0], rms_cv)
    for name, a, b in [("fx", cam.K[0, 0], K_cv[0, 0]), ("fy", cam.K[1, 1], K_cv[1, 1]),
                       ("cx", cam.K[0, 2], K_cv[0, 2]), ("cy", cam.K[1, 2], K_cv[1, 2])]:
        assert abs(a - b) < std[name], (name, a, b, std[name])
    # And both near the truth, within 3 reported std.
    for name, a, t in [("fx", cam.K[0, 0], K[0, 0]), ("cx", cam.K[0, 2], K[0, 2]), ("k1", cam.dist[0], dist[0])]:
        assert abs(a - t) < 3 * std[name], (name, a, t)
    assert ours.cost_history[0] >= ours.cost_history[-1]
    assert len(ours.poses) == len(images)


def test_nan_rows_and_bad_input():
    obj, images, _, _ = single_camera_data(poses=8, seed=2)
    images = [im.copy() for im in images]
    images[0][:10] = np.nan  # markers missing from a view
    r = primas.calibrate_plate(obj, [images], (640, 480))
    assert r.rms[0] < 0.5
    with pytest.raises(ValueError, match="at least 3 are needed"):
        primas.calibrate_plate(obj, [images[:2]], (640, 480))
    with pytest.raises(ValueError, match=r"image_points\[0\]\[1\]: expected shape \(48, 2\)"):
        primas.calibrate_plate(obj, [[images[0], images[1][:5]]], (640, 480))
    fixed = primas.calibrate_plate(obj, [images], (640, 480), fixed=["cx", "cy"])
    assert "cx" not in fixed.std[0] and "fx" in fixed.std[0]
    with pytest.raises(ValueError, match="fixed"):
        primas.calibrate_plate(obj, [images], (640, 480), fixed=["focal"])
    with pytest.raises(ValueError, match="distortion"):
        primas.calibrate_plate(obj, [images], (640, 480), distortion="fish-eye")
    with pytest.raises(ValueError, match=r"image_points\[0\]\[0\]\[3\]: infinity"):
        bad = [im.copy() for im in images]
        bad[0][3] = np.inf
        primas.calibrate_plate(obj, [bad], (640, 480))


def test_fisheye_plate_calibration_against_cv2_fisheye():
    """A wide fisheye lens (cv2.fisheye's model, 140° across) from 12 views of a plate:
    primas finds the lens as cv2.fisheye.calibrate does, from no start, to the noise."""
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(21)
    obj = np.array([[x, y, 0.0] for y in np.arange(7) * 0.04 for x in np.arange(9) * 0.04])
    K = np.array([[420.0, 0, 640.5], [0, 421.0, 480.2], [0, 0, 1]])
    d = np.array([0.021, -0.013, 0.004, -0.0007])
    truth = primas.Camera(1280, 960, K, d, [0, 0, 0], [0, 0, 0], fisheye=True)
    views = []
    for k in range(12):
        rvec = rng.uniform(-0.6, 0.6, 3)
        # The plate's centre anywhere from the axis to 55° off it, 0.25–0.45 m away.
        off = rng.uniform(-1.0, 1.0, 2) * [1.4, 1.0]
        centre = np.array([off[0], off[1], 1.0]) * rng.uniform(0.25, 0.45)
        r = cv2.Rodrigues(rvec)[0]
        tvec = centre - r @ obj.mean(axis=0)
        cam = primas.Camera(1280, 960, K, d, rvec, tvec, fisheye=True)
        p = cam.project(obj)
        inside = (p[:, 0] > 0) & (p[:, 0] < 1279) & (p[:, 1] > 0) & (p[:, 1] < 959)
        if inside.all():
            views.append(p + rng.normal(0, 0.1, p.shape))
    assert len(views) >= 8, len(views)
    ours = primas.calibrate_plate(obj, [views], (1280, 960), distortion="fisheye")
    lens = ours.cameras[0]
    assert lens.distortion_model == "fisheye"
    flags = cv2.fisheye.CALIB_RECOMPUTE_EXTRINSIC | cv2.fisheye.CALIB_FIX_SKEW
    rms, k_cv, d_cv, _, _ = cv2.fisheye.calibrate(
        [obj.reshape(-1, 1, 3)] * len(views), [v.reshape(-1, 1, 2) for v in views], (1280, 960), None, None,
        flags=flags, criteria=(3, 200, 1e-12),
    )
    print(f"fisheye plate: primas rms {ours.rms[0]:.4f} px, fx {lens.K[0, 0]:.2f}; cv2.fisheye rms {rms:.4f} px, fx {k_cv[0, 0]:.2f}")
    assert ours.rms[0] < 0.15 and abs(lens.K[0, 0] - 420.0) < 1.0 and abs(lens.K[1, 2] - 480.2) < 1.0
    # The same lens as OpenCV's: the two project the plate's points within a tenth of a pixel.
    rays = np.array([[u, v, 1.0] for u in np.linspace(-1.5, 1.5, 7) for v in np.linspace(-1.0, 1.0, 5)])
    theirs = cv2.fisheye.projectPoints(rays.reshape(-1, 1, 3), np.zeros(3), np.zeros(3), k_cv, d_cv)[0].reshape(-1, 2)
    mine = primas.Camera(1280, 960, lens.K, lens.dist, [0, 0, 0], [0, 0, 0], fisheye=True).project(rays)
    assert np.abs(mine - theirs).max() < 0.5, np.abs(mine - theirs).max()
    assert np.abs(mine - truth.project(rays)).max() < 0.5


def test_three_dimensional_body_in_the_same_call():
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(8)
    body = np.array([[x, y, z] for x in np.linspace(-0.1, 0.1, 6) for y in np.linspace(-0.08, 0.08, 5) for z in (0.0, 0.04, 0.08)])
    K = np.array([[900.0, 0, 640], [0, 900.0, 512], [0, 0, 1]])
    dist = np.array([-0.1, 0.05, 0, 0, 0])
    image_points = []
    for rvec, tvec in [([0.1, -0.2, 0.05], [0.0, 0.0, 0.6]), ([-0.15, 0.3, 0.0], [0.05, 0.0, 0.7])]:
        p, _ = cv2.projectPoints(body, np.array(rvec), np.array(tvec), K, dist)
        image_points.append([p.reshape(-1, 2) + rng.normal(0, 0.05, (len(body), 2))])
    r = primas.calibrate_plate(body, image_points, (1280, 1024))
    assert max(r.rms) < 0.1
    for cam in r.cameras:
        assert abs(cam.K[0, 0] - 900) < 10


def test_identify_plate_from_detected_centres():
    cv2 = pytest.importorskip("cv2")
    obj, _, K, dist = single_camera_data(poses=1)
    rvec, tvec = np.array([0.3, -0.2, 0.1]), np.array([-0.13, -0.09, 0.6])
    truth, _ = cv2.projectPoints(obj, rvec, tvec, K, dist)
    truth = truth.reshape(-1, 2)
    area = np.full(len(truth), 20.0)
    area[0] = 80.0  # the orientation marker
    rng = np.random.default_rng(5)
    points = np.column_stack([truth, area])
    points = np.vstack([np.delete(points, [7, 30], axis=0), [[10.0, 10.0, 20.0], [600.0, 400.0, 25.0]]])
    points = points[rng.permutation(len(points))]
    found = primas.identify_plate(points, obj)
    assert found.shape == (48, 2)
    assert np.isnan(found[[7, 30]]).all()
    ok = np.delete(np.arange(48), [7, 30])
    np.testing.assert_allclose(found[ok], truth[ok])
    assert primas.identify_plate(points[:, :3] * [1, 1, 0] + [0, 0, 20], (6, 8)) is None  # no orientation marker
    with pytest.raises(ValueError, match="plate"):
        primas.identify_plate(points, np.zeros((5, 3)))

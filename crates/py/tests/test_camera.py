import json

import numpy as np
import pytest

import primas


def random_camera(rng, n_dist=5):
    K = np.array([[rng.uniform(500, 1500), 0, rng.uniform(250, 350)],
                  [0, rng.uniform(400, 1500), rng.uniform(120, 170)],
                  [0, 0, 1.0]])
    dist = np.array([rng.uniform(-0.3, 0.1), rng.uniform(-0.05, 0.05),
                     rng.uniform(-3e-3, 3e-3), rng.uniform(-3e-3, 3e-3), rng.uniform(-0.01, 0.01),
                     rng.uniform(-0.1, 0.3), rng.uniform(-0.05, 0.05), rng.uniform(-0.01, 0.01)])[:n_dist]
    rvec = rng.uniform(-2, 2, 3)
    tvec = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(3, 6)])
    return primas.Camera(604, 288, K, dist, rvec, tvec)


def points_in_view(rng, cam, n):
    z = rng.uniform(2, 5, n)
    pc = np.stack([rng.uniform(-0.3, 0.3, n) * z, rng.uniform(-0.2, 0.2, n) * z, z], axis=1)
    return (pc - cam.tvec) @ cam.R  # R^T (pc - t), row-wise


def test_project_matches_opencv_to_1e9_px():
    cv2 = pytest.importorskip("cv2", reason="opencv-python-headless is a test dependency")
    rng = np.random.default_rng(1)
    worst = 0.0
    for k in range(200):
        # Half with OpenCV's rational model (8 coefficients).
        cam = random_camera(rng, 8 if k % 2 else 5)
        assert cam.distortion_model == ("rational" if k % 2 else "brown-conrady")
        pts = points_in_view(rng, cam, 50)
        ours = cam.project(pts)
        theirs, _ = cv2.projectPoints(pts, cam.rvec, cam.tvec, cam.K, cam.dist)
        worst = max(worst, np.abs(ours - theirs.reshape(-1, 2)).max())
    assert worst < 1e-9, worst


def test_attributes_round_trip():
    rng = np.random.default_rng(2)
    K = np.array([[800.0, 0, 301.5], [0, 510.0, 143.5], [0, 0, 1]])
    cam = primas.Camera(604, 288, K, [-0.1, 0.02], [0.1, -0.2, 0.3], [0.5, 0.1, 4.0], name="left")
    assert (cam.width, cam.height, cam.name) == (604, 288, "left")
    assert cam.distortion_model == "radial2"
    np.testing.assert_array_equal(cam.K, K)
    np.testing.assert_array_equal(cam.dist, [-0.1, 0.02, 0, 0, 0])
    np.testing.assert_allclose(cam.rvec, [0.1, -0.2, 0.3], atol=1e-15)
    np.testing.assert_array_equal(cam.tvec, [0.5, 0.1, 4.0])
    np.testing.assert_allclose(cam.centre, -cam.R.T @ cam.tvec, atol=1e-15)
    # A single point, and a point behind the camera.
    assert cam.project([0.0, 0.0, 5.0]).shape == (2,)
    out = cam.project(np.array([[0.0, 0.0, 5.0], cam.centre - cam.R[2]]))
    assert np.isfinite(out[0]).all() and np.isnan(out[1]).all()
    # Integer input is fine.
    assert cam.project(np.array([[0, 0, 5]])).dtype == np.float64
    del rng


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(K=np.eye(2)), "K: expected shape (3, 3)"),
        (dict(K=[[800, 0, 300], [1, 800, 150], [0, 0, 1]]), "K: must be"),
        (dict(K=[[-800, 0, 300], [0, 800, 150], [0, 0, 1]]), "must be positive"),
        (dict(K=[[np.nan, 0, 300], [0, 800, 150], [0, 0, 1]]), "K: element 0"),
        (dict(dist=[0.1, 0, 0, 0, 0, 0.3]), "dist: 6 coefficients"),
        (dict(dist=[0.1, 0, 0, 0, 0, 0.3, 0, 0, 0.01, 0, 0, 0]), "thin-prism"),
        (dict(dist=["a", "b"]), "dist: dtype"),
        (dict(rvec=[0, 0]), "rvec: expected 3 numbers"),
        (dict(tvec=[0, np.inf, 0]), "tvec"),
        (dict(width=0), "width"),
    ],
)
def test_bad_arguments_raise_value_error(kwargs, message):
    args = dict(width=604, height=288, K=[[800, 0, 300], [0, 800, 150], [0, 0, 1]],
                dist=[0, 0], rvec=[0, 0, 0], tvec=[0, 0, 5])
    args.update(kwargs)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        primas.Camera(**args)


def test_project_rejects_bad_points():
    cam = random_camera(np.random.default_rng(3))
    with pytest.raises(ValueError, match=r"points: expected shape \(N, 3\)"):
        cam.project(np.zeros((4, 2)))
    with pytest.raises(ValueError, match="points: element 4"):
        cam.project(np.array([[0, 0, 5], [0, np.nan, 5]]))
    with pytest.raises(ValueError, match="points: dtype"):
        cam.project(np.array([["x", "y", "z"]]))


def test_camera_file_round_trip(tmp_path):
    rng = np.random.default_rng(4)
    cams = [random_camera(rng), random_camera(rng, n_dist=2)]
    path = tmp_path / "cams.json"
    primas.save_cameras(path, cams)
    doc = json.loads(path.read_text())
    assert doc["format"] == "primas-cameras/1"
    back = primas.load_cameras(str(path))
    for a, b in zip(cams, back):
        np.testing.assert_array_equal(a.K, b.K)
        np.testing.assert_array_equal(a.dist, b.dist)
        np.testing.assert_array_equal(a.tvec, b.tvec)
        np.testing.assert_allclose(a.R, b.R, atol=1e-15)
        assert a.distortion_model == b.distortion_model


def test_bad_camera_file_names_file_and_field(tmp_path):
    cam = random_camera(np.random.default_rng(5))
    path = tmp_path / "cams.json"
    primas.save_cameras(path, [cam])
    doc = json.loads(path.read_text())
    del doc["cameras"][0]["focal_length_px"]
    path.write_text(json.dumps(doc))
    with pytest.raises(ValueError, match=r"cams\.json: field `cameras\[0\]`: missing field `focal_length_px`"):
        primas.load_cameras(path)
    with pytest.raises(FileNotFoundError):
        primas.load_cameras(tmp_path / "absent.json")
    with pytest.raises(ValueError, match=r"cameras\[1\]: expected primas.Camera"):
        primas.save_cameras(path, [cam, "not a camera"])

"""Camera files through the real tools: what primas writes, cv2.FileStorage and aniposelib read
and project the same; what they write, primas reads; OpenPTV's own reader (optv) projects the
test_cavity cameras as primas imports them."""

import pathlib
import warnings

import cv2
import numpy as np
import pytest

import primas

SHARED = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data"


def look_at(centre, target):
    forward = (target - centre) / np.linalg.norm(target - centre)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    r = np.array([right, down, forward])
    return cv2.Rodrigues(r)[0].ravel(), -r @ centre


def rig():
    cams = []
    for i in range(3):
        centre = np.array([3.0 * np.cos(i + 0.3), 3.0 * np.sin(i + 0.3), 1.2 + 0.1 * i])
        rvec, tvec = look_at(centre, np.array([0.1, -0.2, 0.8]))
        k = np.array([[1400.0 + 13.7 * i, 0.0, 640.3 + i], [0.0, 1398.25 - 3.1 * i, 511.9 - 2 * i], [0.0, 0.0, 1.0]])
        dist = np.array([-0.21 + 0.01 * i, 0.093, 1.3e-4, -2.7e-4, -0.011])
        cams.append(primas.Camera(1280, 1024, k, dist, rvec, tvec, name=f"cam{i}"))
    return cams


POINTS = np.array([[0.7 * np.sin(k * 0.37), 0.6 * np.cos(k * 0.91), 0.2 + 0.03 * k] for k in range(50)])


def cv_project(k, dist, rvec, tvec):
    return cv2.projectPoints(POINTS, np.asarray(rvec, float), np.asarray(tvec, float), k, dist)[0].reshape(-1, 2)


@pytest.mark.parametrize("ext,fmt", [("yml", "opencv-yaml"), ("xml", "opencv-xml")])
def test_opencv_filestorage_both_ways(tmp_path, ext, fmt):
    cams = rig()
    path = tmp_path / f"rig.{ext}"
    primas.save_cameras(path, cams, format=fmt)
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert int(fs.getNode("camera_count").real()) == 3
    for i, c in enumerate(cams):
        k = fs.getNode(f"camera_matrix_{i}").mat()
        d = fs.getNode(f"distortion_coefficients_{i}").mat()
        r = fs.getNode(f"rotation_matrix_{i}").mat()
        t = fs.getNode(f"translation_vector_{i}").mat()
        assert int(fs.getNode(f"image_width_{i}").real()) == 1280
        theirs = cv_project(k, d, cv2.Rodrigues(r)[0], t)
        assert np.abs(theirs - c.project(POINTS)).max() < 1e-9
    fs.release()

    # What cv2 writes (OpenCV's calibration-sample names), primas reads.
    c = cams[1]
    path = tmp_path / f"cv.{ext}"
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 1280)
    fs.write("image_height", 1024)
    fs.write("camera_matrix", c.K)
    fs.write("distortion_coefficients", c.dist.reshape(1, 5))
    fs.write("rotation_matrix", c.R)
    fs.write("translation_vector", c.tvec.reshape(3, 1))
    fs.release()
    (back,) = primas.load_cameras(path)
    assert (back.width, back.height) == (1280, 1024)
    assert np.abs(back.project(POINTS) - cv_project(c.K, c.dist, c.rvec, c.tvec)).max() < 1e-9


def test_anipose_both_ways(tmp_path):
    cameras = pytest.importorskip("aniposelib.cameras")
    cams = rig()
    path = tmp_path / "calibration.toml"
    primas.save_cameras(path, cams, format="anipose")
    group = cameras.CameraGroup.load(str(path))
    assert [c.get_name() for c in group.cameras] == ["cam0", "cam1", "cam2"]
    for theirs, ours in zip(group.cameras, cams):
        assert np.abs(theirs.project(POINTS).reshape(-1, 2) - ours.project(POINTS)).max() < 1e-9

    # What aniposelib writes, primas reads.
    written = cameras.CameraGroup(
        [
            cameras.Camera(matrix=c.K, dist=c.dist, size=(c.width, c.height), rvec=c.rvec, tvec=c.tvec, name=f"v{i}")
            for i, c in enumerate(cams)
        ]
    )
    path = tmp_path / "theirs.toml"
    written.dump(str(path))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        back = primas.load_cameras(path)
    assert any("no length unit" in str(w.message) for w in caught)
    for theirs, ours in zip(written.cameras, back):
        assert ours.name == theirs.get_name()
        assert np.abs(theirs.project(POINTS).reshape(-1, 2) - ours.project(POINTS)).max() < 1e-9


def test_openptv_cameras_project_as_optv_does():
    """test_cavity's cameras as primas imports them project the calibration body where optv's own
    reader and projection put it with the media set to air (primas does not yet refract)."""
    optv = pytest.importorskip("optv.calibration")
    imgcoord = pytest.importorskip("optv.imgcoord")
    transforms = pytest.importorskip("optv.transforms")
    parameters = pytest.importorskip("optv.parameters")
    project = SHARED / "openptv-test-cavity" / "calibration"
    if not project.exists():
        pytest.skip(f"{project} is not on this machine")
    with pytest.warns(UserWarning, match="refraction is not yet modelled"):
        ours = primas.load_cameras(project / "parameters" / "ptv.par")
    assert len(ours) == 4
    body = np.loadtxt(project / "cal" / "target_on_a_side.txt")[:, 1:4]
    control = parameters.ControlParams(4)
    control.read_control_par(str(project / "parameters" / "ptv.par"))
    air = parameters.MultimediaParams(n1=1.0, n2=[1.0], d=[6.0], n3=1.0)
    for i, camera in enumerate(ours):
        cal = optv.Calibration()
        ori = project / "cal" / f"cam{i + 1}.tif.ori"
        cal.from_file(str(ori), str(ori.with_suffix(".addpar")))
        metric = imgcoord.image_coordinates(body, cal, air)
        theirs = transforms.convert_arr_metric_to_pixel(metric, control)
        worst = np.abs(camera.project(body / 1000.0) - theirs).max()
        assert worst < 1e-6, f"cam{i + 1}: {worst} px"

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


# OpenPTV counts pixels from the first pixel's corner, primas (as OpenCV) from its centre:
# OpenPTV's pixel coordinates are primas' + 0.5.
OPENPTV_PIXEL_OFFSET = 0.5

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


def anipose_both_ways(tmp_path, cams, camera_class):
    """What primas writes, aniposelib projects the same (1e-9 px); what aniposelib writes with
    `camera_class`, primas reads and projects the same. Returns the read's warnings and cameras."""
    cameras = pytest.importorskip("aniposelib.cameras")
    path = tmp_path / "calibration.toml"
    primas.save_cameras(path, cams, format="anipose")
    group = cameras.CameraGroup.load(str(path))
    assert [c.get_name() for c in group.cameras] == [c.name for c in cams]
    for theirs, ours in zip(group.cameras, cams):
        assert np.abs(theirs.project(POINTS).reshape(-1, 2) - ours.project(POINTS)).max() < 1e-9
    written = cameras.CameraGroup(
        [
            camera_class(matrix=c.K, dist=c.dist, size=(c.width, c.height), rvec=c.rvec, tvec=c.tvec, name=f"v{i}")
            for i, c in enumerate(cams)
        ]
    )
    path = tmp_path / "theirs.toml"
    written.dump(str(path))
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        back = primas.load_cameras(path)
    for theirs, ours in zip(written.cameras, back):
        assert ours.name == theirs.get_name()
        assert np.abs(theirs.project(POINTS).reshape(-1, 2) - ours.project(POINTS)).max() < 1e-9
    return caught, back


def fisheye_rig():
    """The rig with OpenCV's fisheye lens model (cv2.fisheye's k1..k4), no skew."""
    lenses = [[-0.02, 0.004, -0.001, 0.0002], [0.013, -0.006, 0.0009, -0.0001], [0.0, 0.0, 0.0, 0.0]]
    return [
        primas.Camera(c.width, c.height, c.K, d, c.rvec, c.tvec, name=c.name, fisheye=True)
        for c, d in zip(rig(), lenses)
    ]


def test_fisheye_cameras_project_as_cv2_fisheye_and_go_through_anipose(tmp_path):
    """cv2.fisheye's model (anipose's `fisheye = true`, GoPro rigs): primas projects as
    cv2.fisheye.projectPoints (1e-9 px), and its anipose files carry it both ways through
    aniposelib; the formats that cannot hold it refuse by name."""
    cameras = pytest.importorskip("aniposelib.cameras")
    cams = fisheye_rig()
    assert all(c.distortion_model == "fisheye" and len(c.dist) == 4 for c in cams)
    for c in cams:
        theirs = cv2.fisheye.projectPoints(POINTS.reshape(-1, 1, 3), c.rvec, c.tvec, c.K, c.dist)[0].reshape(-1, 2)
        assert np.abs(c.project(POINTS) - theirs).max() < 1e-9
    _, back = anipose_both_ways(tmp_path, cams, cameras.FisheyeCamera)
    assert all(c.distortion_model == "fisheye" for c in back)
    # Two fisheye views triangulate back exactly (the model inverted).
    views = np.stack([c.project(POINTS) for c in cams[:2]])
    assert np.abs(primas.triangulate(cams[:2], views) - POINTS).max() < 1e-9
    with pytest.raises(ValueError, match="fisheye"):
        primas.save_cameras(tmp_path / "fisheye.yml", cams, format="opencv-yaml")


def test_anipose_both_ways(tmp_path):
    cameras = pytest.importorskip("aniposelib.cameras")
    caught, back = anipose_both_ways(tmp_path, rig(), cameras.Camera)
    assert any("no length unit" in str(w.message) for w in caught)
    assert [c.name for c in back] == ["v0", "v1", "v2"]


def _test_cavity(optv_parameters):
    project = SHARED / "openptv-test-cavity" / "calibration"
    if not project.exists():
        pytest.skip(f"{project} is not on this machine")
    with pytest.warns(UserWarning, match="multimedia model is on"):
        ours = primas.load_cameras(project / "parameters" / "ptv.par")
    assert len(ours) == 4
    control = optv_parameters.ControlParams(4)
    control.read_control_par(str(project / "parameters" / "ptv.par"))
    body = np.loadtxt(project / "cal" / "target_on_a_side.txt")[:, 1:4]
    return project, ours, control, body


def _radial_iteration(centre, glass, thickness, media, point, tolerance):
    """The multimedia model solved the classic way (Maas 1992, as liboptv does): in the plane of
    the camera, the point and the window normal, grow the radial distance of a virtual point
    until the refracted path reaches the real one, stopping when the step is below
    `tolerance` (mm); return the virtual point a straight ray sees."""
    n1, n2, n3 = media
    distance = np.linalg.norm(glass)
    normal = glass / distance
    h1 = centre @ normal - distance - thickness
    h3 = distance - point @ normal
    along = (point - centre) - normal * ((point - centre) @ normal)
    radius = np.linalg.norm(along)
    virtual = radius
    for _ in range(200):
        angle = np.arctan(virtual / (h1 + thickness + h3))
        s = np.sin(angle)
        reached = h1 * np.tan(angle) + thickness * np.tan(np.arcsin(s * n1 / n2)) + h3 * np.tan(np.arcsin(s * n1 / n3))
        step = radius - reached
        virtual += step
        if abs(step) < tolerance:
            break
    return centre + along / radius * virtual - normal * (h1 + thickness + h3)


def test_openptv_cameras_project_as_optv_does():
    """test_cavity's cameras as primas imports them (window and water included) project the
    calibration body where optv projects it, up to optv's stopping rule: liboptv iterates the
    refraction until its radial step is below 0.001 mm, which leaves up to ~7e-4 px here. The
    same iteration stopped there reproduces optv's pixels, and run to convergence reproduces
    primas' exact ray tracing, both to 1e-9 px."""
    optv = pytest.importorskip("optv.calibration")
    imgcoord = pytest.importorskip("optv.imgcoord")
    transforms = pytest.importorskip("optv.transforms")
    parameters = pytest.importorskip("optv.parameters")
    project, ours, control, body = _test_cavity(parameters)
    water = control.get_multimedia_params()
    air = parameters.MultimediaParams(n1=1.0, n2=[1.0], d=[6.0], n3=1.0)
    media = (water.get_n1(), water.get_n2()[0], water.get_n3())
    thickness = water.get_d()[0]
    for i, camera in enumerate(ours):
        cal = optv.Calibration()
        ori = project / "cal" / f"cam{i + 1}.tif.ori"
        cal.from_file(str(ori), str(ori.with_suffix(".addpar")))
        theirs = transforms.convert_arr_metric_to_pixel(imgcoord.image_coordinates(body, cal, water), control)
        # OpenPTV counts pixels from the first pixel's corner, primas from its centre.
        mine = camera.project(body / 1000.0) + OPENPTV_PIXEL_OFFSET
        assert np.abs(mine - theirs).max() < 1e-3, f"cam{i + 1}"

        def straight(points):
            return transforms.convert_arr_metric_to_pixel(imgcoord.image_coordinates(points, cal, air), control)

        centre, glass = np.array(cal.get_pos()), np.array(cal.get_glass_vec())
        for tolerance, reference in [(1e-3, theirs), (1e-13, mine)]:
            virtual = np.array([_radial_iteration(centre, glass, thickness, media, p, tolerance) for p in body])
            worst = np.abs(straight(virtual) - reference).max()
            assert worst < 1e-9, f"cam{i + 1}, iteration to {tolerance} mm: {worst} px"


def centred_rig():
    """The rig with its principal points at the sensor centre (639.5, 511.5: pixel centres at
    whole numbers) and one pixel aspect: what an OpenPTV project holds exactly (OpenPTV
    distorts about the sensor centre; ptv.par has one pixel size for all cameras)."""
    cams = []
    for cam in rig():
        k = cam.K.copy()
        k[0, 2], k[1, 2] = 639.5, 511.5
        k[1, 1] = 0.999 * k[0, 0]
        cams.append(primas.Camera(1280, 1024, k, cam.dist, cam.rvec, cam.tvec, name=cam.name))
    return cams


def optv_project(project, index, points_mm, cameras):
    """optv's pixels of points (mm) through camera `index` of an OpenPTV project, in primas'
    convention (optv counts from the first pixel's corner: its pixels less
    OPENPTV_PIXEL_OFFSET); skips without optv."""
    optv = pytest.importorskip("optv.calibration")
    imgcoord = pytest.importorskip("optv.imgcoord")
    transforms = pytest.importorskip("optv.transforms")
    parameters = pytest.importorskip("optv.parameters")
    control = parameters.ControlParams(cameras)
    control.read_control_par(str(project / "parameters" / "ptv.par"))
    cal = optv.Calibration()
    ori = project / "cal" / f"cam{index + 1}.tif.ori"
    cal.from_file(str(ori), str(ori.with_suffix(".addpar")))
    metric = imgcoord.image_coordinates(points_mm, cal, control.get_multimedia_params())
    return transforms.convert_arr_metric_to_pixel(metric, control) - OPENPTV_PIXEL_OFFSET


def test_openptv_projects_primas_writes_are_read_by_optv(tmp_path):
    """A project primas writes (parameters/ptv.par, cal/camN.tif.ori and .addpar) is read by
    optv, which projects as primas does: the straight rig to 1e-6 px, test_cavity's cameras
    through the tank exactly as optv projects its own files (1e-6 px)."""
    parameters = pytest.importorskip("optv.parameters")
    # OpenPTV distorts about the sensor centre: with the principal point there the two
    # models are the same (elsewhere the writer names the difference); ptv.par holds one
    # pixel aspect for all cameras.
    cams = centred_rig()
    written = tmp_path / "straight"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        primas.save_cameras(written / "parameters" / "ptv.par", cams, format="openptv")
    for i, cam in enumerate(cams):
        worst = np.abs(optv_project(written, i, POINTS * 1000.0, 3) - cam.project(POINTS)).max()
        assert worst < 1e-6, f"straight cam{i + 1}: {worst} px"

    project, ours, _, body = _test_cavity(parameters)
    tank = tmp_path / "tank"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        primas.save_cameras(tank / "parameters" / "ptv.par", ours, format="openptv")
    for i in range(4):
        worst = np.abs(optv_project(tank, i, body, 4) - optv_project(project, i, body, 4)).max()
        assert worst < 1e-6, f"tank cam{i + 1}: {worst} px"


def test_openptv_hand_edited_angles_read_as_optv_reads_them(tmp_path):
    """An .ori whose angles were edited and whose matrix was not (a hand-made start): optv's
    read_calibration makes the rotation from the angles, and so does primas (with a note)."""
    pytest.importorskip("optv.calibration")
    cams = centred_rig()
    project = tmp_path / "edited"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        primas.save_cameras(project / "parameters" / "ptv.par", cams, format="openptv")
    ori = project / "cal" / "cam2.tif.ori"
    lines = ori.read_text().splitlines()
    omega, phi, kappa = (float(v) for v in lines[1].split())
    lines[1] = f"{omega + 0.02} {phi - 0.01} {kappa}"
    ori.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ours = primas.load_cameras(project / "parameters" / "ptv.par")
    assert any("rotation matrix differs" in str(w.message) for w in caught), [str(w.message) for w in caught]
    theirs = optv_project(project, 1, POINTS * 1000.0, len(cams))
    worst = np.abs(ours[1].project(POINTS) - theirs).max()
    assert worst < 1e-6, f"{worst} px from optv"
    assert np.abs(ours[1].project(POINTS) - cams[1].project(POINTS)).max() > 1.0, "the edit moved nothing"


def test_openptv_shear_and_scale_read_and_written_as_optv_projects(tmp_path):
    """OpenPTV's affine terms (`scx`, `she` in .addpar) and a principal point off the sensor
    centre, with and without distortion (OpenPTV distorts about the sensor centre): primas
    projects as optv does (1e-6 px), the shear as the camera's skew, and what primas writes
    back optv projects the same."""
    pytest.importorskip("optv.calibration")
    cams = centred_rig()
    project = tmp_path / "sheared"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        primas.save_cameras(project / "parameters" / "ptv.par", cams, format="openptv")
    # cam1 keeps its distortion and gets scx, she and a principal point 0.25, 0.15 mm off the
    # sensor centre; cam2 loses its distortion and gets she and another offset.
    cases = [(1.02, 0.03, (0.25, 0.15), True), (1.0, -0.05, (0.3, -0.2), False)]
    for index, (scx, she, offset, keep) in enumerate(cases):
        addpar = project / "cal" / f"cam{index + 1}.tif.addpar"
        values = addpar.read_text().split()
        if not keep:
            values[:5] = ["0"] * 5
        values[5], values[6] = str(scx), str(she)
        addpar.write_text(" ".join(values) + "\n")
        if offset is not None:
            ori = project / "cal" / f"cam{index + 1}.tif.ori"
            lines = ori.read_text().splitlines()
            lines[7] = f"    {offset[0]} {offset[1]}"
            ori.write_text("\n".join(lines) + "\n")
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        ours = primas.load_cameras(project / "parameters" / "ptv.par")
    assert not any("differs by up to" in str(w.message) for w in caught), [str(w.message) for w in caught]
    assert ours[0].distortion_centre != (0.0, 0.0) and ours[1].distortion_centre == (0.0, 0.0)
    for i in range(2):
        assert ours[i].K[0, 1] != 0.0, f"cam{i + 1}: the shear is not a skew"
        worst = np.abs(ours[i].project(POINTS) - optv_project(project, i, POINTS * 1000.0, len(cams))).max()
        assert worst < 1e-6, f"cam{i + 1}: {worst} px from optv"
    again = tmp_path / "again"
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        primas.save_cameras(again / "parameters" / "ptv.par", ours[:2], format="openptv")
    assert not any("differs by up to" in str(w.message) for w in caught), [str(w.message) for w in caught]
    for i in range(2):
        worst = np.abs(ours[i].project(POINTS) - optv_project(again, i, POINTS * 1000.0, 2)).max()
        assert worst < 1e-6, f"cam{i + 1} written: {worst} px from optv"


def test_openptv_interlaced_fields_project_as_optv_does(tmp_path):
    """ptv.par's chfield (1: odd fields, 2: even fields of an interlaced camera): OpenPTV takes
    field row y as frame row 2y + 1 or 2y, so the camera's pixels are the field's. primas
    projects as optv does (1e-6 px), straight and through test_cavity's tank; what it writes
    back (frames of the field's size) optv projects the same, the odd field's to the
    writer's note of how far its distortion centre moves. Other values are refused."""
    parameters = pytest.importorskip("optv.parameters")
    import shutil

    def with_field(project, field):
        """`project` with ptv.par's chfield set to `field`."""
        par = project / "parameters" / "ptv.par"
        lines = par.read_text().splitlines()
        lines[1 + 2 * int(lines[0]) + 7] = str(field)
        par.write_text("\n".join(lines) + "\n")

    straight = tmp_path / "straight"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        primas.save_cameras(straight / "parameters" / "ptv.par", centred_rig(), format="openptv")
    tank, _, _, body = _test_cavity(parameters)
    cases = [(straight, POINTS * 1000.0, 3), (tank, body, 4)]
    for field in (1, 2):
        for source, points_mm, count in cases:
            project = tmp_path / f"{source.name}-field{field}"
            shutil.copytree(source / "parameters", project / "parameters")
            shutil.copytree(source / "cal", project / "cal")
            with_field(project, field)
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                ours = primas.load_cameras(project / "parameters" / "ptv.par")
            assert any(f"chfield {field}" in str(w.message) for w in caught), [str(w.message) for w in caught]
            again = tmp_path / f"{project.name}-written"
            with warnings.catch_warnings(record=True) as caught:
                warnings.simplefilter("always")
                primas.save_cameras(again / "parameters" / "ptv.par", ours, format="openptv")
            # Written as frames of the field's 512 rows, whose sensor centre (row 256) is the even
            # field's centre; the odd field's lies half a row above, and its distortion is
            # centred there: the writer says how far the written camera moves.
            moved = [str(w.message) for w in caught if "distorts about the sensor centre" in str(w.message)]
            if field == 2 or source == tank:  # test_cavity's lenses have no distortion
                assert not moved, moved
            else:
                assert len(moved) == count, moved
            exact = 0.1 if moved else 1e-6
            for i, camera in enumerate(ours):
                assert camera.height == 512, camera.height
                mine = camera.project(points_mm / 1000.0)
                worst = np.abs(mine - optv_project(project, i, points_mm, count)).max()
                # Through the tank optv stops its refraction iteration at 0.001 mm (see above).
                assert worst < (1e-6 if count == 3 else 1e-3), f"{project.name} cam{i + 1}: {worst} px"
                written = np.abs(optv_project(again, i, points_mm, count) - optv_project(project, i, points_mm, count))
                assert written.max() < exact, f"{project.name} cam{i + 1} written: {written.max()} px"
    with_field(straight, 3)
    with pytest.raises(ValueError, match="chfield"):
        primas.load_cameras(straight / "parameters" / "ptv.par")


def test_camera_with_skew_projects_as_its_k_says():
    """A skewed K (MATLAB's, a DLT's) is kept: x = fx·x″ + s·y″ + cx."""
    k = np.array([[1400.0, 4.5, 640.0], [0.0, 1390.0, 512.0], [0.0, 0.0, 1.0]])
    cam = primas.Camera(1280, 1024, k, np.zeros(5), [0.1, -0.2, 0.05], [0.05, 0.1, 3.0])
    assert np.array_equal(cam.K, k)
    r = cv2.Rodrigues(np.array([0.1, -0.2, 0.05]))[0]
    xc = POINTS @ r.T + [0.05, 0.1, 3.0]
    expected = (xc / xc[:, 2:]) @ k.T
    assert np.abs(cam.project(POINTS) - expected[:, :2]).max() < 1e-9
    with pytest.raises(ValueError, match="K"):
        primas.Camera(1280, 1024, np.array([[1400.0, 0, 640], [1.0, 1390, 512], [0, 0, 1]]), np.zeros(5), [0, 0, 0], [0, 0, 3])


GOPRO = SHARED / "pycalib-gopro15-ba" / "gopro10-wide5.3k.json"


def test_rational_distortion_of_a_real_gopro_as_opencv_projects_and_undistorts():
    """A GoPro HERO10's real 5.3K wide-mode calibration (pycalib, OpenCV's rational model, 8
    coefficients): primas projects as cv2.projectPoints and undistorts as cv2.undistortPoints
    over the whole image, and OpenCV's FileStorage carries the eight both ways."""
    if not GOPRO.exists():
        pytest.skip(f"{GOPRO} is not on this machine")
    import json

    data = json.loads(GOPRO.read_text())
    k, d = np.array(data["K"][0]), np.array(data["d"][0])
    rvec, tvec = np.array([0.1, -0.2, 0.05]), np.array([0.05, 0.1, 3.0])
    cam = primas.Camera(5312, 2988, k, d, rvec, tvec, name="gopro")
    assert cam.distortion_model == "rational" and np.array_equal(cam.dist, d)
    # Points over the wide field, up to 57° off the axis: inside the radius (about 2.7, 70°)
    # where this model's radial map folds back (beyond it a point projects, in OpenCV as in
    # primas, onto the image from the far side of the fold).
    r = cv2.Rodrigues(rvec)[0]
    u, v = np.meshgrid(np.linspace(-1.35, 1.35, 21), np.linspace(-0.8, 0.8, 13))
    rays = np.stack([u.ravel(), v.ravel(), np.ones(u.size)], axis=1)
    world = (rays * 2.0 - tvec) @ r
    ours = cam.project(world)
    theirs = cv2.projectPoints(world, rvec, tvec, k, d)[0].reshape(-1, 2)
    assert np.abs(ours - theirs).max() < 1e-6, np.abs(ours - theirs).max()
    inside = (theirs[:, 0] >= 0) & (theirs[:, 0] < 5312) & (theirs[:, 1] >= 0) & (theirs[:, 1] < 2988)
    assert inside.sum() > 150, inside.sum()
    # Undistorted: two such cameras triangulate the points they see back to 1e-9 m, which
    # needs the rational model inverted exactly (OpenCV's own undistortPoints agrees to its
    # iteration's precision).
    other = primas.Camera(5312, 2988, k, d, np.array([0.12, 0.25, -0.03]), np.array([-0.4, 0.08, 3.1]))
    both = np.stack([ours, other.project(world)])
    in_other = (both[1, :, 0] >= 0) & (both[1, :, 0] < 5312) & (both[1, :, 1] >= 0) & (both[1, :, 1] < 2988)
    seen = inside & in_other
    back = primas.triangulate([cam, other], both[:, seen])
    assert seen.sum() > 100 and np.abs(back - world[seen]).max() < 1e-9, np.abs(back - world[seen]).max()
    normalised = cv2.undistortPoints(theirs[inside].reshape(-1, 1, 2), k, d, criteria=(3, 200, 1e-14)).reshape(-1, 2)
    assert np.abs(normalised - rays[inside][:, :2]).max() < 1e-3
    # FileStorage: eight coefficients written, read by cv2 and read back by primas.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        path = pathlib.Path(__import__("tempfile").mkdtemp()) / "gopro.yml"
        primas.save_cameras(path, [cam], format="opencv-yaml")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    assert np.array_equal(fs.getNode("distortion_coefficients").mat().ravel(), d)
    back = primas.load_cameras(path)[0]
    assert np.abs(back.project(world) - ours).max() < 1e-9

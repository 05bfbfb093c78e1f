"""OpenPTV's test_cavity (real: four cameras, particles in water behind glass) in primas and in
optv, OpenPTV's own bindings, side by side: the same rays through the tank give the same 3D
points."""

import pathlib
import sys
import warnings

import numpy as np
import pytest

import primas

SEQUENCE = pathlib.Path(__file__).resolve().parents[3] / "shared" / "data" / "openptv-test-cavity" / "sequence"
FRAMES = [10001, 10002, 10003, 10004]


# OpenPTV counts pixels from the first pixel's corner, primas from its centre: OpenPTV's
# pixel coordinates are primas' + 0.5 (primas.read_targets and load_cameras convert).
OPENPTV_PIXEL_OFFSET = 0.5


def targets(path):
    """A `_targets` file's centres in primas' pixels, as numpy reads the file."""
    return np.ascontiguousarray(np.loadtxt(path, skiprows=1, ndmin=2)[:, 1:3]) - OPENPTV_PIXEL_OFFSET


def test_triangulation_through_the_tank_equals_optv():
    """Every stored correspondence of the four frames, triangulated by primas with OpenPTV's
    estimator (the mean of pairwise ray midpoints), equals optv's point_positions to 1e-6 mm."""
    calibration = pytest.importorskip("optv.calibration")
    parameters = pytest.importorskip("optv.parameters")
    transforms = pytest.importorskip("optv.transforms")
    orientation = pytest.importorskip("optv.orientation")
    if not SEQUENCE.exists():
        pytest.skip(f"{SEQUENCE} is not on this machine")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cameras = primas.load_cameras(SEQUENCE / "parameters" / "ptv.par")
    control = parameters.ControlParams(4)
    control.read_control_par(str(SEQUENCE / "parameters" / "ptv.par"))
    volume = parameters.VolumeParams()
    volume.read_volume_par(str(SEQUENCE / "parameters" / "criteria.par"))
    cals = []
    for c in range(4):
        cal = calibration.Calibration()
        ori = SEQUENCE / "cal" / f"cam{c + 1}.tif.ori"
        cal.from_file(str(ori), str(ori.with_suffix(".addpar")))
        cals.append(cal)
    worst = 0.0
    for frame in FRAMES:
        pixels = [targets(SEQUENCE / "img_orig" / f"cam{c + 1}.{frame}_targets") for c in range(4)]
        stored = np.loadtxt(SEQUENCE / "res_orig" / f"rt_is.{frame}", skiprows=1, ndmin=2)
        ids = stored[:, 4:8].astype(int)
        ours_in = np.full((4, len(stored), 2), np.nan)
        theirs_in = np.full((len(stored), 4, 2), -1e10)
        for c in range(4):
            optv_pixels = pixels[c] + OPENPTV_PIXEL_OFFSET
            flat = transforms.distorted_to_flat(transforms.convert_arr_pixel_to_metric(optv_pixels, control), cals[c])
            seen = ids[:, c] >= 0
            ours_in[c, seen] = pixels[c][ids[seen, c]]
            theirs_in[seen, c] = flat[ids[seen, c]]
        theirs, _ = orientation.point_positions(theirs_in, control, cals, volume)
        ours = primas.triangulate(cameras, ours_in, method="midpoints") * 1000.0
        worst = max(worst, np.abs(ours - theirs).max())
        optimal = primas.triangulate(cameras, ours_in) * 1000.0
        assert np.isfinite(optimal).all()
    print(f"test_cavity: primas midpoints vs optv point_positions, worst {worst:.1e} mm")
    assert worst < 1e-6, f"{worst} mm"


def test_an_unknown_method_is_refused():
    with pytest.raises(ValueError, match="midpoints"):
        primas.triangulate([], np.zeros((0, 0, 2)), method="dlt")


def test_a_camera_behind_a_window():
    """A camera given a window through Python projects through it, keeps it in its camera
    file, and refuses a window it is not in front of."""
    k = np.array([[2500.0, 0.0, 640.0], [0.0, 2500.0, 512.0], [0.0, 0.0, 1.0]])
    # At z = -0.7 looking along +z (the identity rotation): the glass at z = -0.1.
    camera = primas.Camera(1280, 1024, k, [], [0.0, 0.0, 0.0], [0.0, 0.0, 0.7])
    tank = camera.with_window([0.0, 0.0, -1.0], 0.1, 0.008, n_window=1.49, n_object=1.333)
    assert camera.window is None and tank.window["thickness"] == 0.008
    point = np.array([0.03, -0.02, 0.05])
    assert np.linalg.norm(tank.project(point) - camera.project(point)) > 5.0
    with pytest.raises(ValueError, match="camera side"):
        camera.with_window([0.0, 0.0, 1.0], -0.1, 0.008)
    with pytest.raises(ValueError, match="refractive index"):
        camera.with_window([0.0, 0.0, -1.0], 0.1, 0.008, n_object=0.5)


def test_correspondence_through_the_tank_from_python():
    """primas.correspond on test_cavity's first frame with OpenPTV's settings: several hundred
    quadruplets, every target used at most once, views in rt_is form."""
    if not SEQUENCE.exists():
        pytest.skip(f"{SEQUENCE} is not on this machine")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cameras = primas.load_cameras(SEQUENCE / "parameters" / "ptv.par")
    centres = [targets(SEQUENCE / "img_orig" / f"cam{c + 1}.10001_targets") for c in range(4)]
    volume = [[-np.inf, -np.inf, -0.02], [np.inf, np.inf, 0.02]]
    points, views = primas.correspond(cameras, centres, 0.2 / 0.012, 12.0, volume)
    assert points.shape == (len(views), 3) and views.shape[1] == 4
    assert (views >= 0).sum(axis=1).min() >= 2
    assert ((views >= 0).sum(axis=1) == 4).sum() >= 480
    for c in range(4):
        used = views[:, c][views[:, c] >= 0]
        assert len(np.unique(used)) == len(used)
    with pytest.raises(ValueError, match="volume"):
        primas.correspond(cameras, centres, 16.7, 12.0, [[0, 0], [1, 1]])
    # A band wider than the images would pair every centre with every other: refused.
    with pytest.raises(ValueError, match="epipolar_tol_px 1000000 px: wider than"):
        primas.correspond(cameras, centres, 1e6, 12.0, volume)
    # On two threads the same matches; no threads at all is an error.
    points2, views2 = primas.correspond(cameras, centres, 0.2 / 0.012, 12.0, volume, threads=2)
    assert np.array_equal(views, views2) and np.array_equal(points, points2)
    with pytest.raises(ValueError, match="threads"):
        primas.correspond(cameras, centres, 16.7, 12.0, volume, threads=0)
    with pytest.raises(ValueError, match="threads"):
        primas.correspond(cameras, centres, 16.7, 12.0, volume, threads=100_000)


def test_correspondence_ranked_by_the_targets_as_openptv_ranks():
    """With each target's n, nx, ny and sumg, primas ranks the candidates as OpenPTV does and
    makes more of the stored rt_is rows (OpenPTV's own choices) again: measured 396 of 672 on
    frame 10001 against 315 by the epipolar distances alone (optv 0.3.2: 469)."""
    if not SEQUENCE.exists():
        pytest.skip(f"{SEQUENCE} is not on this machine")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cameras = primas.load_cameras(SEQUENCE / "parameters" / "ptv.par")
    rows = [np.loadtxt(SEQUENCE / "img_orig" / f"cam{c + 1}.10001_targets", skiprows=1) for c in range(4)]
    centres = [r[:, 1:3] - OPENPTV_PIXEL_OFFSET for r in rows]
    blobs = [r[:, 3:7] for r in rows]
    stored = {tuple(r) for r in np.loadtxt(SEQUENCE / "res_orig" / "rt_is.10001", skiprows=1)[:, 4:8].astype(int)}
    volume = [[-np.inf, -np.inf, -0.02], [np.inf, np.inf, 0.02]]
    _, plain = primas.correspond(cameras, centres, 0.2 / 0.012, 12.0, volume)
    _, ranked = primas.correspond(cameras, centres, 0.2 / 0.012, 12.0, volume, blobs=blobs)
    again = [sum(tuple(r) in stored for r in views) for views in (plain, ranked)]
    print(f"stored rt_is rows made again: {again[0]} by distances, {again[1]} ranked by the targets")
    assert again[1] > 1.15 * again[0]
    for c in range(4):
        used = ranked[:, c][ranked[:, c] >= 0]
        assert len(np.unique(used)) == len(used)
    _, threaded = primas.correspond(cameras, centres, 0.2 / 0.012, 12.0, volume, blobs=blobs, threads=2)
    assert np.array_equal(ranked, threaded)
    with pytest.raises(ValueError, match=r"blobs\[1\]: expected shape"):
        primas.correspond(cameras, centres, 16.7, 12.0, volume, blobs=[blobs[0], blobs[1][:-1], blobs[2], blobs[3]])
    with pytest.raises(ValueError, match=r"blobs\[0\]: -1"):
        primas.correspond(cameras, centres, 16.7, 12.0, volume, blobs=[blobs[0] * 0 - 1, *blobs[1:]])
    with pytest.raises(ValueError, match="blobs: 3 cameras"):
        primas.correspond(cameras, centres, 16.7, 12.0, volume, blobs=blobs[:3])


def test_a_recordings_frames_matched_several_at_a_time():
    """primas.correspond_frames over test_cavity's four frames (and each twice, with the
    targets' blobs): frames matched two at a time on two threads give, frame by frame, what
    correspond gives; a bad frame is named."""
    if not SEQUENCE.exists():
        pytest.skip(f"{SEQUENCE} is not on this machine")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cameras = primas.load_cameras(SEQUENCE / "parameters" / "ptv.par")
    rows = [[np.loadtxt(SEQUENCE / "img_orig" / f"cam{c + 1}.{f}_targets", skiprows=1) for c in range(4)] for f in FRAMES]
    frames = [[r[:, 1:3] - OPENPTV_PIXEL_OFFSET for r in frame] for frame in rows] * 2
    blobs = [[r[:, 3:7] for r in frame] for frame in rows] * 2
    volume = [[-np.inf, -np.inf, -0.02], [np.inf, np.inf, 0.02]]
    for given in (None, blobs):
        alone = [primas.correspond(cameras, f, 16.7, 12.0, volume, blobs=b) for f, b in zip(frames, given or [None] * 8)]
        for threads in (1, 2, 3):
            matched = primas.correspond_frames(cameras, frames, 16.7, 12.0, volume, threads=threads, blobs=given)
            assert len(matched) == len(frames)
            for (p, v), (p1, v1) in zip(matched, alone):
                assert np.array_equal(v, v1) and np.array_equal(p, p1)
    assert primas.correspond_frames(cameras, [], 16.7, 12.0, volume, threads=2) == []
    bad = [frames[0], [frames[1][0], frames[1][1][:, :1], frames[1][2], frames[1][3]]]
    with pytest.raises(ValueError, match=r"frames\[1\]: centres\[1\]: expected shape"):
        primas.correspond_frames(cameras, bad, 16.7, 12.0, volume)
    with pytest.raises(ValueError, match="blobs: 7 frames given, frames has 8"):
        primas.correspond_frames(cameras, frames, 16.7, 12.0, volume, blobs=blobs[:7])
    with pytest.raises(ValueError, match="threads"):
        primas.correspond_frames(cameras, frames, 16.7, 12.0, volume, threads=0)
    with pytest.raises(ValueError, match="wider than"):
        primas.correspond_frames(cameras, frames, 1e6, 12.0, volume)


def test_calibration_body_from_four_clicked_points():
    """OpenPTV's calibration from Python: a camera resected from the four points clicked in
    man_ori.dat (nominal interior, the tank's window, no orientation) lands within 10 mm of
    the shipped .ori; refine_body on optv's matched detections then fits better than the .ori."""
    project = SEQUENCE.parent / "calibration"
    derived = SEQUENCE.parent / "derived" / "optv_projection_of_calibration_points.csv"
    if not derived.exists():
        pytest.skip(f"{derived} is not on this machine")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        shipped = primas.load_cameras(project / "parameters" / "ptv.par")
    body = np.loadtxt(project / "cal" / "target_on_a_side.txt")[:, 1:4] / 1000.0
    clicked = np.loadtxt(project / "man_ori.dat")
    ids = np.loadtxt(project / "parameters" / "man_ori.par").astype(int) - 1
    nominal = primas.Camera(1280, 1024, [[70 / 0.012, 0, 640], [0, 70 / 0.012, 512], [0, 0, 1]], [], [0, 0, 0], [0, 0, 1])
    window = shipped[0].window
    nominal = nominal.with_window(window["normal"], window["distance"], window["thickness"],
                                  window["n_camera"], window["n_window"], window["n_object"])
    found = primas.resect(nominal, body[ids[:4]], clicked[:4])
    assert np.linalg.norm(found.centre - shipped[0].centre) < 0.010

    rows = np.genfromtxt(derived, delimiter=",", skip_header=3)
    image_points = []
    for c in range(4):
        pixels = np.full((73, 2), np.nan)
        mine = rows[rows[:, 0] == c + 1]
        pixels[mine[:, 1].astype(int) - 1] = mine[:, 7:9]
        image_points.append(pixels)
    refined = primas.refine_body(shipped, body, image_points, distortion="brown-conrady")
    assert all(after < before for after, before in zip(refined.rms, [1.22, 3.11, 1.63, 1.22]))
    assert refined.cameras[0].window == shipped[0].window
    # The object medium's index as a parameter, one for the four windows. One view of a
    # shallow body tells it poorly (measured: 1.343 ± 0.048 from ptv.par's 1.46, the fit
    # within 0.1 % of the one with it held), so only its sharing and its std are checked.
    indexed = primas.refine_body(shipped, body, image_points, distortion="brown-conrady", refine_object_index=True)
    n = [c.window["n_object"] for c in indexed.cameras]
    std = dict(indexed.std[0])["n_object"]
    print(f"test_cavity's object index: {n[0]:.4f} (ptv.par {shipped[0].window['n_object']}), std {std:.4f}; "
          f"RMS {np.round(indexed.rms, 3)} px against {np.round(refined.rms, 3)}")
    assert max(n) - min(n) < 1e-12 and np.isfinite(std) and 0 < std < 0.2
    assert np.sum(np.square(indexed.rms)) < 1.02 * np.sum(np.square(refined.rms))
    with pytest.raises(ValueError, match="image_points"):
        primas.refine_body(shipped, body, image_points[:2])


def test_stored_particles_link_as_optvs_tracker_does():
    """The particles OpenPTV tracked (the stored rt_is points), linked by primas with the same
    bounds (steps within track.par's 5.5 mm, a step's change within its dacc of 1 mm), and
    by optv's own tracker in the same run: about as many links, most of them the same."""
    pytest.importorskip("optv.tracker")
    if not SEQUENCE.exists():
        pytest.skip(f"{SEQUENCE} is not on this machine")
    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "benchmarks"))
    from ptv_vs_optv import optv_tracker  # the benchmark's run of optv's tracker

    _, _, theirs = optv_tracker()
    points = [np.loadtxt(SEQUENCE / "res_orig" / f"rt_is.{f}", skiprows=1, ndmin=2)[:, 1:4] for f in FRAMES]
    ids = primas.link_particles(points, 5.5, 1.0)
    assert [len(i) for i in ids] == [len(p) for p in points]
    ours = []
    for k in range(len(FRAMES) - 1):
        row_of = {t: i for i, t in enumerate(ids[k])}
        ours.append({(row_of[t], j) for j, t in enumerate(ids[k + 1]) if t in row_of})
    n_ours, n_theirs = sum(map(len, ours)), sum(map(len, theirs))
    shared = sum(len(a & b) for a, b in zip(ours, theirs))
    print(f"links: primas {[len(s) for s in ours]}, optv {[len(s) for s in theirs]}, {shared} the same")
    assert abs(n_ours - n_theirs) <= 0.15 * n_theirs
    assert shared >= 0.8 * n_theirs
    # Bridging the frames a particle is missing from: here every link made without it stays.
    bridged = primas.link_particles(points, 5.5, 1.0, bridge_gaps=True)
    assert [len(i) for i in bridged] == [len(p) for p in points]
    kept = []
    for k in range(len(FRAMES) - 1):
        row_of = {t: i for i, t in enumerate(bridged[k])}
        kept.append({(row_of[t], j) for j, t in enumerate(bridged[k + 1]) if t in row_of})
    assert all(a <= b for a, b in zip(ours, kept))
    # Up to three frames (MyPTV's max_dt): a count, as True is one.
    assert all(np.array_equal(a, b) for a, b in zip(bridged, primas.link_particles(points, 5.5, 1.0, bridge_gaps=1)))
    assert [len(i) for i in primas.link_particles(points, 5.5, 1.0, bridge_gaps=3)] == [len(p) for p in points]
    for bad in [-1, 101]:
        with pytest.raises(ValueError, match="bridge_gaps"):
            primas.link_particles(points, 5.5, 1.0, bridge_gaps=bad)
    with pytest.raises(ValueError, match="max_change"):
        primas.link_particles(points, 5.5, -1.0)
    with pytest.raises(ValueError, match=r"frames\[1\]: expected shape"):
        primas.link_particles([points[0], points[1][:, :2]], 5.5, 1.0)
    with pytest.raises(ValueError, match=r"frames\[0\]: row 2 is not finite"):
        primas.link_particles([np.vstack([points[0][:2], [np.nan, 0, 0]])], 5.5, 1.0)



def test_openptv_files_read_and_written_from_python(tmp_path):
    """OpenPTV's own files as arrays: a `_targets` file as numpy reads it, `rt_is` rows whose
    targets are rows of the `_targets` files and whose points triangulate there, and both
    `rt_is` and `ptv_is` written back to the same values; bad input refused by name."""
    if not SEQUENCE.exists():
        pytest.skip(f"{SEQUENCE} is not on this machine")
    table = [np.loadtxt(SEQUENCE / "img_orig" / f"cam{c + 1}.10001_targets", skiprows=1) for c in range(4)]
    read = [primas.read_targets(SEQUENCE / "img_orig" / f"cam{c + 1}.10001_targets") for c in range(4)]
    for c, (pixels, blobs, rows) in enumerate(read):
        assert np.array_equal(pixels, table[c][:, 1:3] - OPENPTV_PIXEL_OFFSET)
        assert np.array_equal(blobs, table[c][:, 3:7])
        assert np.array_equal(rows, table[c][:, 7].astype(np.int64))
    points_mm, targets_rt = primas.read_rt_is(SEQUENCE / "res_orig" / "rt_is.10001")
    stored = np.loadtxt(SEQUENCE / "res_orig" / "rt_is.10001", skiprows=1)
    assert points_mm.shape == (len(stored), 3) and targets_rt.shape == (len(stored), 4)
    assert np.array_equal(points_mm, stored[:, 1:4]) and np.array_equal(targets_rt, stored[:, 4:8].astype(np.int64))
    # Each point's targets, triangulated through the tank as OpenPTV does, give its stored
    # position to the file's print precision.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cameras = primas.load_cameras(SEQUENCE / "parameters" / "ptv.par")
    quads = np.flatnonzero((targets_rt >= 0).all(axis=1))[:20]
    views = [np.where((targets_rt[quads, c] >= 0)[:, None], read[c][0][targets_rt[quads, c]], np.nan) for c in range(4)]
    again = primas.triangulate(cameras, np.stack(views), method="midpoints") * 1000.0
    assert np.abs(again - points_mm[quads]).max() < 0.0015 + 1e-9
    # Written back, read back: the same values (OpenPTV prints 3 decimals of mm).
    primas.write_rt_is(tmp_path / "rt_is.1", points_mm, targets_rt)
    p, t = primas.read_rt_is(tmp_path / "rt_is.1")
    assert np.array_equal(p, points_mm) and np.array_equal(t, targets_rt)
    prev = np.arange(len(points_mm)) - 1
    nxt = np.where(np.arange(len(points_mm)) % 3 == 0, -1, np.arange(len(points_mm)))
    primas.write_ptv_is(tmp_path / "ptv_is.1", prev, nxt, points_mm)
    first = (tmp_path / "ptv_is.1").read_text().splitlines()[1].split()
    assert first[:2] == ["-1", "-2"], first
    back_prev, back_next, back_points = primas.read_ptv_is(tmp_path / "ptv_is.1")
    assert np.array_equal(back_prev, np.maximum(prev, -1)) and np.array_equal(back_next, nxt)
    assert np.array_equal(back_points, points_mm)
    with pytest.raises(FileNotFoundError, match="no such file"):
        primas.read_targets(tmp_path / "cam1.1_targets")
    (tmp_path / "bad_targets").write_text("3\n   0 1.0 2.0 5 2 2 100 -1\n")
    with pytest.raises(ValueError, match="says 3 rows"):
        primas.read_targets(tmp_path / "bad_targets")
    with pytest.raises(ValueError, match=r"targets\[0, 1\]"):
        primas.write_rt_is(tmp_path / "rt_is.2", points_mm[:1], [[1, 0.5, 2, 3]])
    with pytest.raises(ValueError, match="prev"):
        primas.write_ptv_is(tmp_path / "ptv_is.2", prev[:-1], nxt, points_mm)


def test_openptv_search_settings_from_the_project():
    """test_cavity's own criteria.par and track.par as correspond's and link_particles'
    arguments; they match one frame as the same values typed out do."""
    if not SEQUENCE.exists():
        pytest.skip(f"{SEQUENCE} is not on this machine")
    s = primas.read_openptv_parameters(SEQUENCE / "parameters")
    assert s["epipolar_tol_px"] == pytest.approx(0.2 / 0.012)
    assert np.array_equal(s["volume"], [[-np.inf, -np.inf, -0.02], [np.inf, np.inf, 0.02]])
    assert (s["max_step"], s["max_change"]) == (pytest.approx(0.0055), pytest.approx(0.001))
    assert any("dangle 110" in n for n in s["notes"]), s["notes"]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cameras = primas.load_cameras(SEQUENCE / "parameters" / "ptv.par")
    centres = [primas.read_targets(SEQUENCE / "img_orig" / f"cam{c + 1}.10001_targets")[0] for c in range(4)]
    ours = primas.correspond(cameras, centres, s["epipolar_tol_px"], 12.0, s["volume"])
    typed = primas.correspond(cameras, centres, 0.2 / 0.012, 12.0, [[-np.inf, -np.inf, -0.02], [np.inf, np.inf, 0.02]])
    assert len(ours[0]) > 900 and np.array_equal(ours[0], typed[0]) and np.array_equal(ours[1], typed[1])
    with pytest.raises(FileNotFoundError):
        primas.read_openptv_parameters(SEQUENCE / "no-such-folder")


def test_fewest_views_as_openptvs_allcam_flag(tmp_path):
    """`min_views`: through the tank the four-camera points are those of the full search (the
    larger are taken first), and no point has fewer views; three views keep the triplets.
    ptv.par's allCam_flag gives every camera as read_openptv_parameters' min_views. Fewer
    than 2, or more than the cameras, is refused."""
    if not SEQUENCE.exists():
        pytest.skip(f"{SEQUENCE} is not on this machine")
    import shutil

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cameras = primas.load_cameras(SEQUENCE / "parameters" / "ptv.par")
    centres = [primas.read_targets(SEQUENCE / "img_orig" / f"cam{c + 1}.10001_targets")[0] for c in range(4)]
    volume = [[-np.inf, -np.inf, -0.02], [np.inf, np.inf, 0.02]]
    every, all_views = primas.correspond(cameras, centres, 16.7, 12.0, volume)
    counts = (all_views >= 0).sum(axis=1)
    for fewest in (3, 4):
        points, views = primas.correspond(cameras, centres, 16.7, 12.0, volume, min_views=fewest)
        kept = counts >= fewest
        assert ((views >= 0).sum(axis=1) >= fewest).all()
        assert np.array_equal(views, all_views[kept]) and np.array_equal(points, every[kept]), fewest
        frames = primas.correspond_frames(cameras, [centres], 16.7, 12.0, volume, min_views=fewest)
        assert np.array_equal(frames[0][1], views)
    assert (counts == 2).sum() > 0 and (counts == 3).sum() > 400
    for bad in (1, 5):
        with pytest.raises(ValueError, match="min_views"):
            primas.correspond(cameras, centres, 16.7, 12.0, volume, min_views=bad)
    assert primas.read_openptv_parameters(SEQUENCE / "parameters")["min_views"] == 2
    project = tmp_path / "allcam"
    shutil.copytree(SEQUENCE / "parameters", project / "parameters")
    par = project / "parameters" / "ptv.par"
    lines = par.read_text().splitlines()
    lines[1 + 2 * int(lines[0]) + 1] = "1"
    par.write_text("\n".join(lines) + "\n")
    settings = primas.read_openptv_parameters(project / "parameters")
    assert settings["min_views"] == 4
    assert any("allCam_flag" in n for n in settings["notes"]), settings["notes"]

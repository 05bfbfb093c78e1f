"""Particle tracking through water: primas vs OpenPTV (optv, PyPI) on OpenPTV's own experiment.

test_cavity (`../shared/data/openptv-test-cavity/sequence`): four cameras behind a glass wall,
1,100-1,900 particle images per camera and frame, frames 10001-10004. Both tools get the same
cameras (.ori/.addpar + ptv.par's media), the same targets, the same observed volume
(criteria.par: depths Z -20..20 mm; its X -40..40 mm are only where OpenPTV interpolates the
depth limits, so X is not bounded) and the same epipolar band (eps0 = 0.2 mm on the
sensor = 16.7 px); primas' reprojection gate is 12 px (this calibration leaves stored
correspondences 4-12 px off in their worst view). Per frame: quadruplets, triplets, pairs,
median ray skew (optv's own ray convergence measure on each tool's matches), how many of the
stored rt_is rows each reproduces with the same target ids, and the time per frame (best of
3; optv's includes its per-frame undistortion, MatchedCoords); then the four frames (four
times over) as a recording, in one `correspond_frames` call: on one thread, and two frames at
a time on two threads, as `reconstruct --particles --threads 2` matches a recording. primas'
call returns the 3D points (Gauss-Newton on the reprojection error, with covariances); optv's
returns target sets, which its users triangulate with `point_positions` (as pyptv does): its
time from the frame to 3D points is the two together, timed as well.

Then tracking: the stored rt_is particles of the four frames linked by optv's own tracker
(liboptv's trackcorr with track.par: search box 5.5 mm, dacc 1 mm, run in a scratch copy of
the sequence) and by primas.link_particles with the same bounds; links per frame pair, how many
are the same, how many move with their neighbours (a step within 1 mm of the median step of
its six nearest links: the flow is smooth at the particles' spacing), and the time (optv's
includes reading and writing its files). The same for primas' own correspondences above.

Last, two cameras: each of the six camera pairs alone, matched by optv and by primas (only
pairs can be found). Each pair is judged against OpenPTV's own stored rt_is particles of three
or four views: confirmed (the same two targets), contradicted (either target belongs to a
stored particle that the other camera sees elsewhere or not at all), or unknown.

Run: .venv/bin/python benchmarks/ptv_vs_optv.py   (pip install optv)
"""

import sys
import warnings
from pathlib import Path

import numpy as np

import primas

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import best_of  # noqa: E402

SEQUENCE = Path(__file__).resolve().parents[2] / "shared" / "data" / "openptv-test-cavity" / "sequence"
FRAMES = [10001, 10002, 10003, 10004]
# OpenPTV's pixel coordinates count from the first pixel's corner, primas' from its centre.
OPENPTV_PIXEL_OFFSET = 0.5


def main():
    try:
        from optv.calibration import Calibration
        from optv.correspondences import MatchedCoords, correspondences
        from optv.orientation import point_positions
        from optv.parameters import ControlParams, VolumeParams
        from optv.tracking_framebuf import read_targets
        from optv.transforms import convert_arr_pixel_to_metric, distorted_to_flat
    except ImportError:
        sys.exit("optv is not installed: pip install optv")
    if not SEQUENCE.exists():
        sys.exit(f"{SEQUENCE} is not on this machine")
    control = ControlParams(4)
    control.read_control_par(str(SEQUENCE / "parameters" / "ptv.par"))
    volume = VolumeParams()
    volume.read_volume_par(str(SEQUENCE / "parameters" / "criteria.par"))
    cals = []
    for c in range(4):
        cal = Calibration()
        ori = SEQUENCE / "cal" / f"cam{c + 1}.tif.ori"
        cal.from_file(str(ori), str(ori.with_suffix(".addpar")))
        cals.append(cal)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cameras = primas.load_cameras(SEQUENCE / "parameters" / "ptv.par")
    eps_px = volume.get_eps0() / control.get_pixel_size()[0]
    box = [[-np.inf, -np.inf, -0.02], [np.inf, np.inf, 0.02]]

    def skew(sets, flat):
        """optv's ray convergence (mean pairwise ray distance, mm) of each target set."""
        tg = np.full((len(sets), 4, 2), -1e10)
        for c in range(4):
            seen = sets[:, c] >= 0
            tg[seen, c] = flat[c][sets[seen, c]]
        return point_positions(tg, control, cals, volume)[1]

    print(f"test_cavity, eps {eps_px:.1f} px; per frame: quads/triplets/pairs, median skew mm, rt_is rows, ms")
    totals = {"primas": 0.0, "optv": 0.0, "primas, 2 threads": 0.0, "optv, to 3D points": 0.0}
    own_points = []
    all_pixels, all_views = [], []
    for frame in FRAMES:
        rows = [np.loadtxt(SEQUENCE / "img_orig" / f"cam{c + 1}.{frame}_targets", skiprows=1) for c in range(4)]
        # primas counts pixels from the first pixel's centre, OpenPTV from its corner.
        pixels = [np.ascontiguousarray(r[:, 1:3] - OPENPTV_PIXEL_OFFSET) for r in rows]
        # Each target's n, nx, ny, sumg: OpenPTV ranks its candidates by them.
        blobs = [np.ascontiguousarray(r[:, 3:7]) for r in rows]
        flat = [
            distorted_to_flat(convert_arr_pixel_to_metric(pixels[c] + OPENPTV_PIXEL_OFFSET, control), cals[c])
            for c in range(4)
        ]
        stored = np.loadtxt(SEQUENCE / "res_orig" / f"rt_is.{frame}", skiprows=1)[:, 4:8].astype(int)
        stored_rows = {tuple(r) for r in stored}

        images = [read_targets(str(SEQUENCE / "img_orig" / f"cam{c + 1}."), frame) for c in range(4)]

        def run_optv():
            matched = [MatchedCoords(images[c], control, cals[c]) for c in range(4)]
            return correspondences(images, matched, cals, volume, control)

        def run_optv_points():
            """optv from the frame to 3D points: its matches triangulated as pyptv does."""
            matched = [MatchedCoords(images[c], control, cals[c]) for c in range(4)]
            _, corresp, _ = correspondences(images, matched, cals, volume, control)
            ids = np.concatenate(corresp, axis=1)
            flat = np.array([matched[c].get_by_pnrs(ids[c]) for c in range(4)])
            return point_positions(flat.transpose(1, 0, 2), control, cals, volume)[0]

        def run_primas(threads=1, with_blobs=False):
            return primas.correspond(
                cameras, pixels, eps_px, 12.0, box, threads=threads, blobs=blobs if with_blobs else None
            )

        t_optv, (sets, corresp, _) = best_of(run_optv, 3)
        t_optv_points, optv_points = best_of(run_optv_points, 3)
        totals["optv, to 3D points"] += t_optv_points
        t_primas, (points, views) = best_of(run_primas, 3)
        own_points.append(points * 1000.0)
        all_pixels.append(pixels)
        all_views.append(views)
        t_blobs, (_, views_blobs) = best_of(lambda: run_primas(with_blobs=True), 3)
        t_threads, (_, views_threads) = best_of(lambda: run_primas(2), 3)
        assert np.array_equal(views, views_threads), "two threads found other matches"
        totals["primas, 2 threads"] += t_threads
        # optv's cliques as target indices per camera (its pnr are the files' rows here).
        theirs = np.concatenate([np.asarray(c).T for c in corresp], axis=0)
        for name, found, t in [("primas", views, t_primas), ("+blobs", views_blobs, t_blobs), ("optv", theirs, t_optv)]:
            n_views = (found >= 0).sum(axis=1)
            same = sum(tuple(r) in stored_rows for r in found)
            print(
                f"  {frame} {name:>6}: {(n_views == 4).sum():4d}/{(n_views == 3).sum():4d}/{(n_views == 2).sum():3d}"
                f"  {np.median(skew(found, flat)):.3f} mm  {same:4d}/{len(stored)}  {t * 1000:7.1f} ms"
            )
            totals[name] = totals.get(name, 0.0) + t
    print(f"time per frame: primas {totals['primas'] / 4 * 1000:.1f} ms, optv {totals['optv'] / 4 * 1000:.1f} ms, "
          f"ratio optv/primas {totals['optv'] / totals['primas']:.2f}; primas on two threads (the same matches) "
          f"{totals['primas, 2 threads'] / 4 * 1000:.1f} ms, ratio {totals['optv'] / totals['primas, 2 threads']:.2f}")
    print(f"from the frame to 3D points: optv (correspondences + point_positions) "
          f"{totals['optv, to 3D points'] / 4 * 1000:.1f} ms, primas (the same call as above) "
          f"{totals['primas'] / 4 * 1000:.1f} ms, ratio {totals['optv, to 3D points'] / totals['primas']:.2f}")
    # A recording's frames are independent: `correspond_frames` matches them two at a time,
    # one thread each, as `primas reconstruct --particles --threads 2` does; the four frames
    # four times over, so that the two threads end together. One thread as well: a
    # recording's frames in one call, without Python's per-frame call.
    recording = all_pixels * 4
    for threads in (1, 2):
        t_frames, matched = best_of(
            lambda: primas.correspond_frames(cameras, recording, eps_px, 12.0, box, threads=threads), 3
        )
        assert all(np.array_equal(v, m[1]) for v, m in zip(all_views * 4, matched)), "the recording matched otherwise"
        per_frame = t_frames / len(recording)
        print(f"a recording's frames, {threads} at a time on {threads} thread(s) (correspond_frames, the same "
              f"matches): {per_frame * 1000:.1f} ms a frame, ratio optv/primas {totals['optv'] / 4 / per_frame:.2f}, "
              f"to 3D points {totals['optv, to 3D points'] / 4 / per_frame:.2f}")
    tracking(own_points)
    two_cameras(cameras, cals, volume, eps_px, box)


def coherent(points, links):
    """Fraction of links whose step is within 1 mm of the median step of the six nearest links
    of the same frame pair."""
    from scipy.spatial import cKDTree

    deviations = []
    for k, pairs in enumerate(links):
        pairs = sorted(pairs)
        at = np.array([points[k][a] for a, _ in pairs])
        step = np.array([points[k + 1][b] - points[k][a] for a, b in pairs])
        _, near = cKDTree(at).query(at, k=7)
        deviations.extend(np.linalg.norm(step - np.median(step[near[:, 1:]], axis=1), axis=1))
    return np.mean(np.asarray(deviations) <= 1.0)


def links_of(ids):
    """Per frame pair, the links (row in frame k, row in frame k + 1) of per-frame track ids."""
    out = []
    for k in range(len(ids) - 1):
        row_of = {t: i for i, t in enumerate(ids[k])}
        out.append({(row_of[t], j) for j, t in enumerate(ids[k + 1]) if t in row_of})
    return out


def quiet_c_output():
    """Silences what C code prints (liboptv's tracker reports every step) until closed."""
    import contextlib
    import ctypes
    import os

    @contextlib.contextmanager
    def quiet():
        sys.stdout.flush()
        saved, devnull = os.dup(1), os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        try:
            yield
        finally:
            ctypes.CDLL(None).fflush(None)
            os.dup2(saved, 1)
            os.close(saved)
            os.close(devnull)

    return quiet()


def optv_tracker(repeat=1):
    """optv's own tracker (liboptv's trackcorr with the sequence's track.par) over the stored
    rt_is files of the four frames, in a scratch copy of the sequence: (best time of `repeat`
    runs, the TrackingParams, per frame pair the links (row in frame k, row in frame k + 1)
    it writes into ptv_is)."""
    import os
    import shutil
    import tempfile

    from optv.calibration import Calibration
    from optv.parameters import ControlParams, SequenceParams, TrackingParams, VolumeParams
    from optv.tracker import Tracker

    here = os.getcwd()
    with tempfile.TemporaryDirectory() as scratch:
        scratch = Path(scratch)
        for name in ["cal", "parameters"]:
            shutil.copytree(SEQUENCE / name, scratch / name)
        shutil.copytree(SEQUENCE / "img_orig", scratch / "img")
        os.chdir(scratch)
        try:
            control = ControlParams(4)
            control.read_control_par("parameters/ptv.par")
            volume = VolumeParams()
            volume.read_volume_par("parameters/criteria.par")
            track = TrackingParams()
            track.read_track_par("parameters/track.par")
            sequence = SequenceParams(num_cams=4)
            sequence.read_sequence_par("parameters/sequence.par", 4)
            cals = []
            for c in range(4):
                cal = Calibration()
                cal.from_file(f"cal/cam{c + 1}.tif.ori", f"cal/cam{c + 1}.tif.addpar")
                cals.append(cal)

            def run():
                shutil.rmtree("res", ignore_errors=True)
                shutil.copytree(SEQUENCE / "res_orig", "res")
                with quiet_c_output():
                    Tracker(control, volume, track, sequence, cals).full_forward()

            t, _ = best_of(run, repeat)
            links = []
            for frame in FRAMES[:-1]:
                rows = np.loadtxt(f"res/ptv_is.{frame}", skiprows=1, ndmin=2)
                links.append({(i, int(n)) for i, n in enumerate(rows[:, 1]) if n >= 0})
        finally:
            os.chdir(here)
    return t, track, links


def tracking(own_points):
    """optv's tracker against primas.link_particles on the stored particles, and primas on its
    own correspondences (`own_points[f]`, mm)."""
    stored = [np.loadtxt(SEQUENCE / "res_orig" / f"rt_is.{f}", skiprows=1, ndmin=2)[:, 1:4] for f in FRAMES]
    t_optv, track, theirs = optv_tracker(repeat=3)
    box, dacc = track.get_dvxmax(), track.get_dacc()
    t_ours, ids = best_of(lambda: primas.link_particles(stored, box, dacc), 5)
    ours = links_of(ids)
    shared = sum(len(a & b) for a, b in zip(ours, theirs))
    print(f"tracking the stored particles (box {box} mm, dacc {dacc} mm); links per frame pair, moving with "
          f"their neighbours, time for the four frames:")
    for name, links, t in [("optv", theirs, t_optv), ("primas", ours, t_ours)]:
        print(f"  {name:>6}: {[len(s) for s in links]} = {sum(map(len, links))}, "
              f"{100 * coherent(stored, links):.0f} %, {t * 1000:.1f} ms")
    print(f"  the same links: {shared}")
    own = links_of(primas.link_particles(own_points, box, dacc))
    print(f"  primas on its own correspondences ({[len(p) for p in own_points]} points): "
          f"{[len(s) for s in own]} = {sum(map(len, own))}, {100 * coherent(own_points, own):.0f} %")


def two_cameras(cameras, cals, volume, eps_px, box):
    """Each camera pair of the four alone, matched by optv and by primas, judged against the
    stored particles of three or four views."""
    import os
    import tempfile

    from optv.correspondences import MatchedCoords, correspondences
    from optv.parameters import ControlParams
    from optv.tracking_framebuf import read_targets

    lines = (SEQUENCE / "parameters" / "ptv.par").read_text().split("\n")
    totals = {}
    here = os.getcwd()
    with tempfile.TemporaryDirectory() as scratch:
        for a, b in [(a, b) for a in range(4) for b in range(a + 1, 4)]:
            # ptv.par for the two: their image and calibration lines, then the rest.
            par = Path(scratch) / "ptv.par"
            par.write_text("\n".join(["2", *lines[1 + 2 * a : 3 + 2 * a], *lines[1 + 2 * b : 3 + 2 * b], *lines[9:]]))
            control = ControlParams(2)
            control.read_control_par(str(par))
            for frame in FRAMES:
                os.chdir(SEQUENCE)
                try:
                    images = [read_targets(f"img_orig/cam{c + 1}.", frame) for c in (a, b)]
                finally:
                    os.chdir(here)
                rows = [np.loadtxt(SEQUENCE / "img_orig" / f"cam{c + 1}.{frame}_targets", skiprows=1) for c in (a, b)]
                pixels = [np.ascontiguousarray(r[:, 1:3] - OPENPTV_PIXEL_OFFSET) for r in rows]
                matched = [MatchedCoords(images[k], control, [cals[a], cals[b]][k]) for k in range(2)]
                _, corresp, _ = correspondences(images, matched, [cals[a], cals[b]], volume, control)
                theirs = np.concatenate([np.asarray(c).T for c in corresp], axis=0)
                _, ours = primas.correspond([cameras[a], cameras[b]], pixels, eps_px, 12.0, box)
                stored = np.loadtxt(SEQUENCE / "res_orig" / f"rt_is.{frame}", skiprows=1)[:, 4:8].astype(int)
                stored = stored[(stored >= 0).sum(axis=1) >= 3]
                # Each stored particle's target in the other camera (-1: not seen there).
                partner_a = {r[a]: r[b] for r in stored if r[a] >= 0}
                partner_b = {r[b]: r[a] for r in stored if r[b] >= 0}
                for name, found in (("optv", theirs), ("primas", ours)):
                    t = totals.setdefault(name, np.zeros(4, int))
                    for i, j in found[:, :2]:
                        kind = 1 if partner_a.get(i, -2) == j else 2 if i in partner_a or j in partner_b else 3
                        t[0] += 1
                        t[kind] += 1
    print("two cameras, each of the six pairs alone over the four frames: pairs found, and against the stored "
          "particles of three or four views confirmed / contradicted / unknown")
    for name, (found, right, wrong, unknown) in totals.items():
        print(f"  {name:>6}: {found:5d} pairs, {right:5d} confirmed ({100 * right / found:.0f} %), "
              f"{wrong:5d} contradicted ({100 * wrong / found:.0f} %), {unknown:4d} unknown")


if __name__ == "__main__":
    main()

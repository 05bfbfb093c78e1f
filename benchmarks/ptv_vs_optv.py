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
3; optv's includes its per-frame undistortion, MatchedCoords).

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
    totals = {"primas": 0.0, "optv": 0.0, "primas, 2 threads": 0.0}
    for frame in FRAMES:
        pixels = [
            np.ascontiguousarray(np.loadtxt(SEQUENCE / "img_orig" / f"cam{c + 1}.{frame}_targets", skiprows=1)[:, 1:3])
            for c in range(4)
        ]
        flat = [distorted_to_flat(convert_arr_pixel_to_metric(pixels[c], control), cals[c]) for c in range(4)]
        stored = np.loadtxt(SEQUENCE / "res_orig" / f"rt_is.{frame}", skiprows=1)[:, 4:8].astype(int)
        stored_rows = {tuple(r) for r in stored}

        images = [read_targets(str(SEQUENCE / "img_orig" / f"cam{c + 1}."), frame) for c in range(4)]

        def run_optv():
            matched = [MatchedCoords(images[c], control, cals[c]) for c in range(4)]
            return correspondences(images, matched, cals, volume, control)

        def run_primas(threads=1):
            return primas.correspond(cameras, pixels, eps_px, 12.0, box, threads=threads)

        t_optv, (sets, corresp, _) = best_of(run_optv, 3)
        t_primas, (_, views) = best_of(run_primas, 3)
        t_threads, (_, views_threads) = best_of(lambda: run_primas(2), 3)
        assert np.array_equal(views, views_threads), "two threads found other matches"
        totals["primas, 2 threads"] += t_threads
        # optv's cliques as target indices per camera (its pnr are the files' rows here).
        theirs = np.concatenate([np.asarray(c).T for c in corresp], axis=0)
        for name, found, t in [("primas", views, t_primas), ("optv", theirs, t_optv)]:
            n_views = (found >= 0).sum(axis=1)
            same = sum(tuple(r) in stored_rows for r in found)
            print(
                f"  {frame} {name:>6}: {(n_views == 4).sum():4d}/{(n_views == 3).sum():4d}/{(n_views == 2).sum():3d}"
                f"  {np.median(skew(found, flat)):.3f} mm  {same:4d}/{len(stored)}  {t * 1000:7.1f} ms"
            )
            totals[name] += t
    print(f"time per frame: primas {totals['primas'] / 4 * 1000:.1f} ms, optv {totals['optv'] / 4 * 1000:.1f} ms, "
          f"ratio optv/primas {totals['optv'] / totals['primas']:.2f}; primas on two threads (the same matches) "
          f"{totals['primas, 2 threads'] / 4 * 1000:.1f} ms, ratio {totals['optv'] / totals['primas, 2 threads']:.2f}")


if __name__ == "__main__":
    main()

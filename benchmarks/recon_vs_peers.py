"""Reconstruction speed and accuracy: primas vs OpenCV, aniposelib and OpenPTV, same points.

* Unlabeled markers (the whole job: correspondence + triangulation + tracking):
  primas.reconstruct on the sim's walking person (30 markers, PRIMAS cameras, σ = 0.1 px),
  frames per second on one core; OpenPTV's correspondence search (optv) on the same frames
  when it is installed, with its match rate and ghost count.
* Labelled triangulation (every marker seen by ≥ 2 cameras, true labels given):
  primas.triangulate vs aniposelib CameraGroup.triangulate (all views, undistorted) and, on
  the first two cameras, cv2.triangulatePoints (after cv2.undistortPoints), points per
  second and RMS error against the truth.

Run: .venv/bin/python benchmarks/recon_vs_peers.py   (pip install aniposelib optv for the peers)
"""

import sys
import time
from pathlib import Path

import numpy as np

import primas

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import best_of  # noqa: E402


def timed(f, repeat=3):
    return best_of(f, repeat)


def labelled(data):
    """(C, N, 2) observations with NaN where unseen, and the (N, 3) truth."""
    cams, frames, labels, truth = data["cameras"], data["frames"], data["labels"], data["truth"]
    C, F, M = len(cams), len(frames), truth.shape[1]
    obs = np.full((C, F * M, 2), np.nan)
    for f in range(F):
        for c in range(C):
            obs[c, f * M + labels[f][c]] = frames[f][c]
    seen = (~np.isnan(obs[:, :, 0])).sum(axis=0) >= 2
    return obs[:, seen], truth.reshape(-1, 3)[seen]


def optv_rig(cams):
    """OpenPTV cameras equal to ours (checked: same pixels to 1e-13 px without distortion,
    0.004 px with it; optv's radial terms are in sensor mm, k_i scaled by cc^(2i))."""
    from optv.calibration import Calibration
    from optv.parameters import ControlParams

    pix_x = 0.01  # mm, arbitrary: optv works in sensor millimetres
    cpar = ControlParams(len(cams))
    c0 = cams[0]
    cpar.set_image_size((c0.width, c0.height))
    fx, fy = c0.K[0, 0], c0.K[1, 1]
    pix_y = pix_x * fx / fy
    cpar.set_pixel_size((pix_x, pix_y))
    mm = cpar.get_multimedia_params()
    mm.set_layers([1.0], [1.0])
    mm.set_n1(1.0)
    mm.set_n3(1.0)
    cals = []
    for c in cams:
        M = c.R.T @ np.diag([1.0, -1.0, -1.0])  # the paper's / photogrammetry's M
        phi = np.arcsin(np.clip(M[0, 2], -1, 1))
        omega, kappa = np.arctan2(-M[1, 2], M[2, 2]), np.arctan2(-M[0, 1], M[0, 0])
        fx, fy, cx, cy = c.K[0, 0], c.K[1, 1], c.K[0, 2], c.K[1, 2]
        cc = fx * pix_x
        cal = Calibration()
        cal.set_pos(c.centre)
        cal.set_angles(np.array([omega, phi, kappa]))
        cal.set_primary_point(np.array([(cx - c.width / 2) * pix_x, (c.height / 2 - cy) * pix_y, cc]))
        cal.set_glass_vec(np.array([0.0, 0.0, 1.0]))
        cal.set_radial_distortion(np.array([c.dist[0] / cc**2, c.dist[1] / cc**4, 0.0]))
        cal.set_decentering(np.zeros(2))
        cal.set_affine_trans(np.array([1.0, 0.0]))
        cals.append(cal)
    return cpar, cals, pix_x


def score(points, label_sets, truth_f):
    """(correct markers, ghosts): a point is the marker of its centres it lies nearest to,
    if within 10 mm; otherwise a ghost."""
    correct, ghosts = set(), 0
    for p, labels in zip(points, label_sets):
        if not np.isfinite(p).all():
            continue
        d = {l: np.linalg.norm(p - truth_f[l]) for l in labels}
        best = min(d, key=d.get)
        if d[best] < 0.01:
            correct.add(best)
        else:
            ghosts += 1
    return correct, ghosts


def compare_optv(n_cams, frames):
    from optv.correspondences import MatchedCoords, correspondences
    from optv.parameters import VolumeParams
    from optv.tracking_framebuf import TargetArray

    data = primas.sim_walk(n_cams, frames, noise=0.1, seed=1)
    cams, F, L, T = data["cameras"], data["frames"], data["labels"], data["truth"]
    cpar, cals, pix_x = optv_rig(cams)
    vpar = VolumeParams()
    vpar.set_X_lay([-3.0, 3.0])
    vpar.set_Zmin_lay([-0.2, -0.2])
    vpar.set_Zmax_lay([2.2, 2.2])
    # Targets all carry the same pixel counts and grey sum, so its size and brightness
    # criteria pass everything (huge values overflow in optv; 0.5 is enough).
    vpar.set_cn(0.5)
    vpar.set_cnx(0.5)
    vpar.set_cny(0.5)
    vpar.set_csumg(0.0)
    vpar.set_corrmin(0.0)
    vpar.set_eps0(0.6 * pix_x)  # the same 6σ epipolar band as ours, in sensor mm
    visible = sum(((np.stack([np.isin(np.arange(30), L[f][c]) for c in range(n_cams)]).sum(0)) >= 2).sum() for f in range(frames))
    t_optv, found_optv, ghosts_optv = 0.0, 0, 0
    for f in range(frames):
        targets, corrected = [], []
        for c in range(n_cams):
            ta = TargetArray(len(F[f][c]))
            for k, (x, y) in enumerate(F[f][c]):
                ta[k].set_pos((x, y))
                ta[k].set_pnr(k)
                ta[k].set_pixel_counts(25, 5, 5)
                ta[k].set_sum_grey_value(1000)
            targets.append(ta)
        t = time.perf_counter()
        for c in range(n_cams):
            corrected.append(MatchedCoords(targets[c], cpar, cals[c]))
        _, corresp, _ = correspondences(targets, corrected, cals, vpar, cpar)
        t_optv += time.perf_counter() - t
        obs, label_sets = [], []
        for clique in corresp:
            for j in range(clique.shape[1]):
                o = np.full((n_cams, 2), np.nan)
                labels = []
                for c in range(n_cams):
                    k = clique[c, j]
                    if k >= 0:
                        o[c] = F[f][c][k]
                        labels.append(int(L[f][c][k]))
                obs.append(o)
                label_sets.append(labels)
        if obs:
            pts = primas.triangulate(cams, np.stack(obs, axis=1), sigma=0.1)
            correct, ghosts = score(pts, label_sets, T[f])
            found_optv += len(correct)
            ghosts_optv += ghosts
    t_ours, rec = timed(lambda: primas.reconstruct(cams, F, sigma=0.1), repeat=1)
    # Our points, scored the same way (labels of the centres each point used are not exposed
    # in Python, so match each track point to the nearest true marker instead).
    found_ours, ghosts_ours = 0, 0
    for f in range(frames):
        pts = rec.points[f][np.isfinite(rec.points[f][:, 0])]
        seen_markers = {int(l) for c in range(n_cams) for l in L[f][c]}
        d = np.linalg.norm(pts[:, None, :] - T[f][None], axis=2)
        near = d.min(axis=1) < 0.01
        found_ours += len({int(i) for i in d.argmin(axis=1)[near]} & seen_markers)
        ghosts_ours += int((~near).sum())
    print(f"  {n_cams} cameras, {frames} frames, {visible} markers seen by >= 2 cameras:")
    print(f"    optv correspondences (+ primas.triangulate): {100 * found_optv / visible:6.2f} % matched, {ghosts_optv} ghosts, {frames / t_optv:7.0f} frames/s")
    print(f"    primas.reconstruct:                          {100 * found_ours / visible:6.2f} % matched, {ghosts_ours} ghosts, {frames / t_ours:7.0f} frames/s")


def main():
    frames = 3000
    print(f"walking person, 30 markers, sigma 0.1 px, {frames} frames, one core")
    for n_cams in [2, 3, 6]:
        data = primas.sim_walk(n_cams, frames, noise=0.1, seed=1)
        cams = data["cameras"]
        dt, rec = timed(lambda: primas.reconstruct(cams, data["frames"], sigma=0.1), repeat=2)
        print(f"  primas.reconstruct, {n_cams} cameras: {frames / dt:8.0f} frames/s")

    data = primas.sim_walk(6, frames, noise=0.1, seed=1)
    cams = data["cameras"]
    obs, truth = labelled(data)
    n = obs.shape[1]
    print(f"\nlabelled triangulation, 6 cameras, {n} points")
    dt, ours = timed(lambda: primas.triangulate(cams, obs, sigma=0.1))
    rms = lambda p: np.sqrt(np.nanmean(np.sum((p - truth) ** 2, axis=1))) * 1e3
    print(f"  primas.triangulate           {n / dt:10.0f} points/s   3D RMS {rms(ours):.3f} mm")
    try:
        from aniposelib.cameras import Camera as ACam, CameraGroup

        group = CameraGroup([ACam(matrix=c.K, dist=c.dist, size=(c.width, c.height), rvec=c.rvec, tvec=c.tvec) for c in cams])
        dt_a, theirs = timed(lambda: group.triangulate(obs, undistort=True, progress=False), repeat=1)
        print(f"  aniposelib.triangulate       {n / dt_a:10.0f} points/s   3D RMS {rms(theirs):.3f} mm   ({dt_a / dt:.0f}x slower)")
    except ImportError:
        print("  aniposelib not installed")
    try:
        import cv2

        both = ~np.isnan(obs[0, :, 0]) & ~np.isnan(obs[1, :, 0])
        o2, t2 = obs[:2, both], truth[both]

        def cv_tri():
            P, pts = [], []
            for k in range(2):
                c = cams[k]
                und = cv2.undistortPoints(o2[k].reshape(-1, 1, 2), c.K, c.dist).reshape(-1, 2)
                P.append(np.hstack([c.R, c.tvec[:, None]]))
                pts.append(und.T)
            h = cv2.triangulatePoints(P[0], P[1], pts[0], pts[1])
            return (h[:3] / h[3]).T

        dt_c, cvp = timed(cv_tri)
        dt_o, ours2 = timed(lambda: primas.triangulate(cams[:2], o2, sigma=0.1))
        r = lambda p: np.sqrt(np.mean(np.sum((p - t2) ** 2, axis=1))) * 1e3
        print(f"  two cameras, {both.sum()} points: cv2.triangulatePoints {both.sum() / dt_c:9.0f} points/s, RMS {r(cvp):.3f} mm;"
              f" primas {both.sum() / dt_o:9.0f} points/s, RMS {r(ours2):.3f} mm")
    except ImportError:
        print("  OpenCV not installed")

    print("\nunlabeled correspondence vs OpenPTV (optv)")
    try:
        # liboptv handles at most four cameras (more crash it).
        for n_cams in [2, 3, 4]:
            compare_optv(n_cams, 1000)
    except ImportError:
        print("  optv not installed")


if __name__ == "__main__":
    main()

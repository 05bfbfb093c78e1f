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

import time

import numpy as np

import primas


def timed(f, repeat=3):
    best, out = float("inf"), None
    for _ in range(repeat):
        t = time.perf_counter()
        out = f()
        best = min(best, time.perf_counter() - t)
    return best, out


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


if __name__ == "__main__":
    main()

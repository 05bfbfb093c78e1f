"""Wand calibration, full mode (every camera's exterior, interior and radial distortion with
the stick constraints of eq. 8): primas vs scipy.optimize.least_squares with a sparse
Jacobian (how aniposelib and Argus-style tools solve it) vs Ceres through pyceres (Schur
solver), on the same data, from the same start, with the same model, in one run.

6 PRIMAS cameras around a 3 m volume, a 3-marker 0.5 m wand, 10,000 frames, sigma 0.1 px.
The start is primas' automatic estimate (essential matrices + known length), with every
focal length 1 % off and no distortion, so that the interiors have something to do.

Ceres' cost functions are Python (pyceres has no compiled one for a stick), so its
evaluation time is Python's; its own linear solver time is printed beside the total.

Run: .venv/bin/python benchmarks/wand_vs_scipy_ceres.py [--frames N] [--skip-ceres]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np
import scipy
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "crates/py/tests"))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from test_wand import rig, wand_data  # noqa: E402

import primas  # noqa: E402
from timing import best_of  # noqa: E402

WAND = np.array([0.0, 0.2, 0.5])


def rodrigues(rvecs):
    """(N, 3) rotation vectors -> (N, 3, 3) matrices."""
    theta = np.linalg.norm(rvecs, axis=1)[:, None, None]
    k = rvecs / np.maximum(np.linalg.norm(rvecs, axis=1, keepdims=True), 1e-300)
    K = np.zeros((len(rvecs), 3, 3))
    K[:, 0, 1], K[:, 0, 2], K[:, 1, 2] = -k[:, 2], k[:, 1], -k[:, 0]
    K[:, 1, 0], K[:, 2, 0], K[:, 2, 1] = k[:, 2], -k[:, 1], k[:, 0]
    return np.eye(3) + np.sin(theta) * K + (1 - np.cos(theta)) * K @ K


class Problem:
    """The observations and the shared start."""

    def __init__(self, obs, start):
        self.n_cams = obs.shape[1]
        sticks = start.sticks
        used = ~np.isnan(sticks[:, 0, 0])
        f, c, m = np.nonzero(~np.isnan(obs[..., 0]) & used[:, None, None])
        self.f, self.c, self.m = f, c, m
        self.px = obs[f, c, m]
        self.frames = np.nonzero(used)[0]
        self.stick_index = -np.ones(len(used), int)
        self.stick_index[self.frames] = np.arange(len(self.frames))
        self.s = self.stick_index[f]
        self.D = (WAND - WAND[0])[m]
        self.cams = start.cameras
        self.origin = sticks[self.frames, 0]
        self.direction = sticks[self.frames, 1]
        self.obs = obs.copy()
        self.obs[~used] = np.nan


def interior(cam):
    K, d = cam.K, cam.dist
    return np.array([K[0, 0], K[1, 1], K[0, 2], K[1, 2], d[0], d[1]])


def project(R, t, intr, X):
    Xc = np.einsum("nij,nj->ni", R, X) + t
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    r2 = x * x + y * y
    radial = 1 + intr[:, 4] * r2 + intr[:, 5] * r2 * r2
    return np.stack([intr[:, 2] + intr[:, 0] * x * radial, intr[:, 3] + intr[:, 1] * y * radial], axis=1)


# --- scipy ---------------------------------------------------------------------------------


def scipy_solve(p):
    n_cams, n_st = p.n_cams, len(p.frames)
    # Camera 0: interior (6); others: rvec, tvec, interior (12); sticks: X1 (3), phi, xi (2).
    cam_off = [0] + [6 + 12 * (c - 1) for c in range(1, n_cams)]
    n_cam_params = 6 + 12 * (n_cams - 1)
    ext0 = (p.cams[0].rvec, p.cams[0].tvec)
    x0 = []
    for c, cam in enumerate(p.cams):
        if c > 0:
            x0 += list(cam.rvec) + list(cam.tvec)
        x0 += list(interior(cam))
    d = p.direction
    phi, xi = np.arctan2(d[:, 1], d[:, 0]), np.arccos(np.clip(d[:, 2], -1, 1))
    x0 = np.concatenate([np.array(x0), np.column_stack([p.origin, phi, xi]).ravel()])

    def unpack(x):
        rv = np.zeros((n_cams, 3))
        tv = np.zeros((n_cams, 3))
        intr = np.zeros((n_cams, 6))
        rv[0], tv[0] = ext0
        intr[0] = x[0:6]
        for c in range(1, n_cams):
            o = cam_off[c]
            rv[c], tv[c], intr[c] = x[o:o + 3], x[o + 3:o + 6], x[o + 6:o + 12]
        st = x[n_cam_params:].reshape(n_st, 5)
        return rv, tv, intr, st

    def fun(x):
        rv, tv, intr, st = unpack(x)
        R = rodrigues(rv)
        ph, xi_ = st[p.s, 3], st[p.s, 4]
        dirs = np.stack([np.cos(ph) * np.sin(xi_), np.sin(ph) * np.sin(xi_), np.cos(xi_)], axis=1)
        X = st[p.s, :3] + p.D[:, None] * dirs
        return (project(R[p.c], tv[p.c], intr[p.c], X) - p.px).ravel()

    rows, cols = [], []
    n = len(p.px)
    for k in range(2):
        r = 2 * np.arange(n) + k
        o = np.array(cam_off)[p.c]
        width = np.where(p.c == 0, 6, 12)
        for j in range(12):
            ok = j < width
            rows.append(r[ok])
            cols.append(o[ok] + j)
        for j in range(5):
            rows.append(r)
            cols.append(n_cam_params + 5 * p.s + j)
    rows, cols = np.concatenate(rows), np.concatenate(cols)
    sparsity = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(2 * n, len(x0))).tocsr()
    t = time.perf_counter()
    res = least_squares(fun, x0, jac_sparsity=sparsity, method="trf", x_scale="jac", tr_solver="lsmr",
                        ftol=1e-10, xtol=1e-12, gtol=1e-12, max_nfev=200)
    elapsed = time.perf_counter() - t
    return elapsed, 2 * res.cost, res.nfev, res.njev, np.sum(fun(x0) ** 2)


# --- Ceres ---------------------------------------------------------------------------------


def quat_from_matrix(R):
    """Eigen order (x, y, z, w)."""
    w = np.sqrt(max(0.0, 1 + R[0, 0] + R[1, 1] + R[2, 2])) / 2
    if w > 1e-3:
        return np.array([(R[2, 1] - R[1, 2]) / (4 * w), (R[0, 2] - R[2, 0]) / (4 * w), (R[1, 0] - R[0, 1]) / (4 * w), w])
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    q = np.zeros(4)
    q[i] = np.sqrt(max(0.0, 1 + R[i, i] - R[j, j] - R[k, k])) / 2
    q[j] = (R[j, i] + R[i, j]) / (4 * q[i])
    q[k] = (R[k, i] + R[i, k]) / (4 * q[i])
    q[3] = (R[k, j] - R[j, k]) / (4 * q[i])
    return q


def ceres_solve(p):
    import pyceres

    class StickReprojection(pyceres.CostFunction):
        """Markers of one stick seen by one camera: params q (4), t (3), interior (6), and the
        stick as one block (X1, phi, xi) so that Ceres' Schur solver can eliminate it."""

        def __init__(self, pixels, dists):
            super().__init__()
            self.pixels, self.dists = pixels, dists
            self.set_num_residuals(2 * len(dists))
            self.set_parameter_block_sizes([4, 3, 6, 5])

        def Evaluate(self, params, residuals, jacobians):
            q, t, intr, stick = params
            x1, ph, xi = stick[:3], stick[3], stick[4]
            d = np.array([np.cos(ph) * np.sin(xi), np.sin(ph) * np.sin(xi), np.cos(xi)])
            d_ph = np.array([-np.sin(ph) * np.sin(xi), np.cos(ph) * np.sin(xi), 0.0])
            d_xi = np.array([np.cos(ph) * np.cos(xi), np.sin(ph) * np.cos(xi), -np.sin(xi)])
            v, w = q[:3], q[3]
            fx, fy, cx, cy, k1, k2 = intr
            for i, D in enumerate(self.dists):
                X = x1 + D * d
                vx = np.cross(v, X)
                RX = X + 2 * w * vx + 2 * np.cross(v, vx)
                Xc = RX + t
                x, y = Xc[0] / Xc[2], Xc[1] / Xc[2]
                r2 = x * x + y * y
                radial = 1 + k1 * r2 + k2 * r2 * r2
                residuals[2 * i] = cx + fx * x * radial - self.pixels[i, 0]
                residuals[2 * i + 1] = cy + fy * y * radial - self.pixels[i, 1]
                if jacobians is None:
                    continue
                dr = 2 * k1 + 4 * k2 * r2  # d radial / d r2
                # d(u, v)/d(x, y)
                J_xy = np.array([[fx * (radial + x * dr * 2 * x), fx * x * dr * 2 * y],
                                 [fy * y * dr * 2 * x, fy * (radial + y * dr * 2 * y)]])
                iz = 1 / Xc[2]
                J_n = np.array([[iz, 0, -x * iz], [0, iz, -y * iz]])
                J_c = J_xy @ J_n  # d pixel / d Xc
                skew = lambda a: np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
                dv = -2 * w * skew(X) + 2 * (np.dot(v, X) * np.eye(3) + np.outer(v, X) - 2 * np.outer(X, v))
                dw = 2 * vx
                Rm = np.eye(3) + 2 * w * skew(v) + 2 * skew(v) @ skew(v)
                rows = slice(2 * i, 2 * i + 2)
                if jacobians[0] is not None:
                    J = jacobians[0].reshape(-1, 4)
                    J[rows, :3] = J_c @ dv
                    J[rows, 3] = J_c @ dw
                if jacobians[1] is not None:
                    jacobians[1].reshape(-1, 3)[rows] = J_c
                if jacobians[2] is not None:
                    J = jacobians[2].reshape(-1, 6)
                    J[rows] = np.array([[x * radial, 0, 1, 0, fx * x * r2, fx * x * r2 * r2],
                                        [0, y * radial, 0, 1, fy * y * r2, fy * y * r2 * r2]])
                J_X = J_c @ Rm
                if jacobians[3] is not None:
                    J = jacobians[3].reshape(-1, 5)
                    J[rows, :3] = J_X
                    J[rows, 3] = D * (J_X @ d_ph)
                    J[rows, 4] = D * (J_X @ d_xi)
            return True

    quats = [quat_from_matrix(cam.R) for cam in p.cams]
    trans = [np.array(cam.tvec, float) for cam in p.cams]
    intrs = [interior(cam) for cam in p.cams]
    d = p.direction
    phi, xi = np.arctan2(d[:, 1], d[:, 0]), np.arccos(np.clip(d[:, 2], -1, 1))
    sticks = [np.concatenate([p.origin[i], [phi[i], xi[i]]]) for i in range(len(p.frames))]
    problem = pyceres.Problem()
    costs = []
    for s, frame in enumerate(p.frames):
        for c in range(p.n_cams):
            seen = ~np.isnan(p.obs[frame, c, :, 0])
            if not seen.any():
                continue
            cost = StickReprojection(p.obs[frame, c, seen], (WAND - WAND[0])[seen])
            costs.append(cost)
            problem.add_residual_block(cost, None, [quats[c], trans[c], intrs[c], sticks[s]])
    for c in range(p.n_cams):
        problem.set_manifold(quats[c], pyceres.EigenQuaternionManifold())
    problem.set_parameter_block_constant(quats[0])
    problem.set_parameter_block_constant(trans[0])
    options = pyceres.SolverOptions()
    options.linear_solver_type = pyceres.LinearSolverType.DENSE_SCHUR
    options.num_threads = 1
    options.function_tolerance = 1e-10
    options.gradient_tolerance = 1e-12
    options.parameter_tolerance = 1e-12
    options.max_num_iterations = 200
    summary = pyceres.SolverSummary()
    t = time.perf_counter()
    pyceres.solve(options, problem, summary)
    elapsed = time.perf_counter() - t
    return elapsed, 2 * summary.final_cost, summary.num_successful_steps + summary.num_unsuccessful_steps, \
        summary.linear_solver_time_in_seconds, 2 * summary.initial_cost


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--frames", type=int, default=10000)
    ap.add_argument("--skip-ceres", action="store_true")
    ap.add_argument("--skip-scipy", action="store_true")
    args = ap.parse_args()
    cams = rig(6)
    obs, _ = wand_data(cams, WAND, frames=args.frames, seed=2)
    start_cams = [cams[0]] + [primas.Camera(604, 288, c.K * [[1.01], [1.01], [1]], [0.0, 0.0], [0, 0, 0], [0, 0, 0])
                              for c in cams[1:]]
    t = time.perf_counter()
    start = primas.calibrate_wand(start_cams, obs, WAND, refine_interior=True, loss="linear", max_iterations=0)
    t_start = time.perf_counter() - t
    p = Problem(obs, start)
    print(f"6 cameras x {args.frames} wand frames, {len(p.px)} marker observations, full mode "
          f"({6 + 12 * 5} camera + {5 * len(p.frames)} stick parameters); automatic start {t_start * 1e3:.0f} ms, "
          f"start cost {start.cost_history[0]:.1f} px^2")
    best, ours = best_of(lambda: primas.calibrate_wand(start.cameras, p.obs, WAND, refine_interior=True,
                                                       loss="linear", start="given"), 3)
    # The same call with no iteration: sticks from the given cameras, one linearisation and
    # the covariance; what is left over is the iterations' own time.
    setup, _ = best_of(lambda: primas.calibrate_wand(start.cameras, p.obs, WAND, refine_interior=True,
                                                     loss="linear", start="given", max_iterations=0), 3)
    it = ours.iterations
    err = max(np.linalg.norm(ours.cameras[c].centre - cams[c].centre) for c in range(6))
    print(f"  primas:                {best:8.3f} s  {it:3d} iterations  {(best - setup) / it * 1e3:8.1f} ms/iteration  "
          f"final cost {ours.cost_history[-1]:.4f} px^2  (set-up + covariance {setup * 1e3:.0f} ms; max centre error "
          f"{err * 1e3:.2f} mm, wand score {ours.wand_score:.3f})")
    if not args.skip_scipy:
        t_sp, cost_sp, nfev, njev, c0 = scipy_solve(p)
        print(f"  scipy {scipy.__version__} least_squares: {t_sp:8.3f} s  {njev:3d} Jacobians  {t_sp / max(njev, 1) * 1e3:8.1f} ms/iteration  "
              f"final cost {cost_sp:.4f} px^2  (start {c0:.1f})  -> primas {t_sp / best:.0f}x faster")
    if not args.skip_ceres:
        t_ce, cost_ce, iters, t_lin, c0 = ceres_solve(p)
        print(f"  Ceres (pyceres, DENSE_SCHUR): {t_ce:8.3f} s  {iters:3d} iterations  {t_ce / max(iters, 1) * 1e3:8.1f} ms/iteration  "
              f"final cost {cost_ce:.4f} px^2  (start {c0:.1f}); its linear solver alone {t_lin:.3f} s "
              f"-> primas {t_ce / best:.0f}x faster in total, {t_lin / best:.1f}x vs Ceres' solver time alone")


if __name__ == "__main__":
    main()

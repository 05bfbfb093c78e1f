"""Triangulate marker centres into 3D with each point's standard deviation.

    python examples/triangulate.py

Three cameras around a 2 m volume see 500 points with 0.2 px of centroid noise. The RMS
error of the triangulated points against the truth is compared with the standard
deviations primas predicts for them: the two agree when the noise is what was said.
"""

import numpy as np

import primas


def look_at(centre, target=(0.0, 0.0, 1.0)):
    """rvec, tvec of a camera at `centre` looking at `target`, image y down."""
    forward = np.asarray(target) - centre
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    down = np.cross(forward, right)
    R = np.array([right, down, forward])
    angle = np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))
    axis = np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]]) / (2 * np.sin(angle))
    return axis * angle, -R @ centre


def main() -> None:
    rng = np.random.default_rng(3)
    K = np.array([[1500.0, 0, 1024.0], [0, 1500.0, 544.0], [0, 0, 1]])
    cameras = []
    for i in range(3):
        a = 2 * np.pi * i / 3
        rvec, tvec = look_at(np.array([4 * np.cos(a), 4 * np.sin(a), 2.0]))
        cameras.append(primas.Camera(2048, 1088, K, [-0.05, 0.01], rvec, tvec, name=f"cam{i}"))
    truth = rng.uniform([-1, -1, 0], [1, 1, 2], (500, 3))
    sigma = 0.2
    centres = np.array([c.project(truth) + rng.normal(0, sigma, (len(truth), 2)) for c in cameras])  # (C, N, 2)
    centres[2, :100] = np.nan  # the third camera does not see the first 100 points
    points, std = primas.triangulate(cameras, centres, return_std=True, sigma=sigma)
    error = points - truth
    print(f"{len(points)} points from {len(cameras)} cameras, {sigma} px noise")
    rms = 1e3 * np.sqrt(np.mean(error**2, axis=0))
    predicted = 1e3 * np.sqrt(np.mean(std**2, axis=0))
    print(f"  RMS error per coordinate   {rms.round(4).tolist()} mm")
    print(f"  predicted (RMS of the std) {predicted.round(4).tolist()} mm")
    print(f"  two views: {1e3 * np.sqrt(np.mean(error[:100] ** 2)):.3f} mm, three: {1e3 * np.sqrt(np.mean(error[100:] ** 2)):.3f} mm")


if __name__ == "__main__":
    main()

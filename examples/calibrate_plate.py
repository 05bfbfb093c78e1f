"""Plate calibration from marker centres, with no initial estimate (the paper's SMAC).

    python examples/calibrate_plate.py

The centres here are projections of a 6 × 8 plate (5 cm spacing) held in 12 poses in front
of two cameras, with 0.1 px of noise; with a real plate they come from `primas.detect` or
`primas.detect_footage`, ordered by `primas.identify_plate`. The result is compared with the
cameras that made the centres.
"""

import numpy as np

import primas

ROWS, COLS, SPACING = 6, 8, 0.05


def rotation(rx: float, ry: float) -> np.ndarray:
    cx, sx, cy, sy = np.cos(rx), np.sin(rx), np.cos(ry), np.sin(ry)
    return np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]]) @ np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])


def main() -> None:
    rng = np.random.default_rng(7)
    plate = np.array([[c * SPACING, r * SPACING, 0.0] for r in range(ROWS) for c in range(COLS)])
    K = np.array([[1400.0, 0, 640.0], [0, 1400.0, 512.0], [0, 0, 1]])
    truth = [
        primas.Camera(1280, 1024, K, [-0.1, 0.05], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0], name="left"),
        primas.Camera(1280, 1024, K, [-0.08, 0.03], [0.0, -0.35, 0.0], [0.4, 0.0, 0.07], name="right"),
    ]
    image_points = [[] for _ in truth]
    for _ in range(12):
        R = rotation(rng.uniform(-0.5, 0.5), rng.uniform(-0.5, 0.5))
        t = np.array([rng.uniform(-0.15, 0.1), rng.uniform(-0.15, 0.05), rng.uniform(0.9, 1.3)])
        world = plate @ R.T + t
        for c, camera in enumerate(truth):
            pixels = camera.project(world) + rng.normal(0, 0.1, (len(plate), 2))
            outside = (pixels[:, 0] < 0) | (pixels[:, 0] > 1279) | (pixels[:, 1] < 0) | (pixels[:, 1] > 1023)
            pixels[outside] = np.nan  # markers a camera did not see are NaN rows
            image_points[c].append(pixels)
    result = primas.calibrate_plate(plate, image_points, (1280, 1024), distortion="radial2")
    print(f"{result.iterations} iterations; RMS per camera {np.round(result.rms, 4).tolist()} px")
    for camera, true, std in zip(result.cameras, truth, result.std):
        fx, fy, cx, cy = camera.K[0, 0], camera.K[1, 1], camera.K[0, 2], camera.K[1, 2]
        print(f"  {true.name}: fx {fx:.2f} ± {std['fx']:.2f} (true {true.K[0, 0]:.0f}), fy {fy:.2f}, "
              f"cx {cx:.2f} ± {std['cx']:.2f}, cy {cy:.2f}; k1 {camera.dist[0]:.4f} (true {true.dist[0]:.4f})")
    # The world frame is the plate in its first pose; the baseline between the cameras is
    # frame-free: compare it with the truth's 0.4 m.
    baseline = np.linalg.norm(result.cameras[1].centre - result.cameras[0].centre)
    true_baseline = np.linalg.norm(truth[1].centre - truth[0].centre)
    print(f"baseline {baseline:.5f} m (true {true_baseline:.5f} m)")
    primas.save_cameras("plate-cameras.json", result.cameras)
    print("wrote plate-cameras.json")


if __name__ == "__main__":
    main()

"""Plate calibration, one camera, 20 poses, OpenCV's 5-coefficient model: primas vs
cv2.calibrateCamera on identical data, timed in the same run (best of 5, one thread).

Run: .venv/bin/python benchmarks/plate_vs_opencv.py
"""

import sys
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "crates/py/tests"))
from test_calibrate import single_camera_data  # noqa: E402

import primas  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from timing import best_of as best  # noqa: E402

cv2.setNumThreads(1)


def main():
    obj, images, K, dist = single_camera_data(poses=20)
    objs = [obj.astype(np.float32)] * len(images)
    imgs = [im.astype(np.float32) for im in images]
    t_cv, (rms_cv, K_cv, d_cv, _, _) = best(lambda: cv2.calibrateCamera(objs, imgs, (640, 480), None, None))
    t_us, ours = best(lambda: primas.calibrate_plate(obj, [images], (640, 480), distortion="brown-conrady"))
    cam = ours.cameras[0]
    print("one camera, 20 poses x 48 markers, sigma 0.1 px, 5 distortion coefficients")
    print(f"  OpenCV {cv2.__version__} calibrateCamera: {t_cv * 1e3:8.2f} ms  RMS {rms_cv:.6f} px  fx {K_cv[0, 0]:.3f} fy {K_cv[1, 1]:.3f} cx {K_cv[0, 2]:.3f} cy {K_cv[1, 2]:.3f}")
    print(f"  primas.calibrate_plate:       {t_us * 1e3:8.2f} ms  RMS {ours.rms[0]:.6f} px  fx {cam.K[0, 0]:.3f} fy {cam.K[1, 1]:.3f} cx {cam.K[0, 2]:.3f} cy {cam.K[1, 2]:.3f}  ({ours.iterations} iterations)")
    print("  std: " + ", ".join(f"{k} {v:.3g}" for k, v in ours.std[0].items() if k in ("fx", "fy", "cx", "cy", "k1")))
    print(f"  speed-up {t_cv / t_us:.1f}x; RMS difference {abs(ours.rms[0] - rms_cv):.2e} px; truth fx {K[0, 0]}, cx {K[0, 2]}")


if __name__ == "__main__":
    main()

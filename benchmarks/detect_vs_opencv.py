"""Marker detection speed: primas (the firmware's code, via Python) vs OpenCV, one core.

Same rendered frames for every contender, best of 7 batches, ns per pixel:
  * primas.detect(frame, t) — threshold, runs, merging, eq. 1 + grey centres (the whole path);
  * OpenCV: cv2.threshold(frame, t-1, 255, THRESH_BINARY) + cv2.connectedComponentsWithStats
    with its defaults (CV_32S labels), and the fastest options found here
    (connectedComponentsWithStatsWithAlgorithm, CV_16U labels, CCL_BBDT / CCL_SPAGHETTI);
  * floors: np.count_nonzero(frame >= t) and np.copyto (memcpy) of the frame.
The Rust-only figure (no Python call overhead) comes from
`cargo bench -p primas-firmware-core --bench pipeline_speed`.

Run: .venv/bin/python benchmarks/detect_vs_opencv.py
"""

import time

import cv2
import numpy as np

import primas

cv2.setNumThreads(1)


def best_ns(f, min_batch_s=0.02):
    reps = 1
    while True:
        t = time.perf_counter()
        for _ in range(reps):
            f()
        if time.perf_counter() - t >= min_batch_s:
            break
        reps *= 2
    best = float("inf")
    for _ in range(7):
        t = time.perf_counter()
        for _ in range(reps):
            f()
        best = min(best, (time.perf_counter() - t) / reps)
    return best * 1e9


def opencv_fast(frame, t):
    _, binary = cv2.threshold(frame, t - 1, 255, cv2.THRESH_BINARY)
    return cv2.connectedComponentsWithStatsWithAlgorithm(binary, 8, cv2.CV_16U, cv2.CCL_BBDT)


def opencv_spaghetti(frame, t):
    _, binary = cv2.threshold(frame, t - 1, 255, cv2.THRESH_BINARY)
    return cv2.connectedComponentsWithStatsWithAlgorithm(binary, 8, cv2.CV_16U, cv2.CCL_SPAGHETTI)


def opencv_default(frame, t):
    _, binary = cv2.threshold(frame, t - 1, 255, cv2.THRESH_BINARY)
    return cv2.connectedComponentsWithStats(binary)


def main():
    t = 60
    print(f"OpenCV {cv2.__version__}, numpy {np.__version__}, primas {primas.__version__}; one thread")
    header = f"{'frame':<30} {'primas':>9} {'ring':>9} {'cv fast':>9} {'cv spag':>9} {'cv dflt':>9} {'count':>9} {'memcpy':>9} {'cv fast/primas':>15} {'primas/count':>13}"
    print(header)
    for name, w, h, n, radius, aspect in [
        ("PRIMAS 604x288, 30 markers", 604, 288, 30, (1.5, 6.0), 1.573),
        ("modern 2048x1088, 200", 2048, 1088, 200, (2.0, 8.0), 1.0),
    ]:
        frame, truth = primas.render_spots(w, h, n, radius=radius, aspect=aspect, seed=1)
        found = primas.detect(frame, t)
        n_cv = opencv_fast(frame, t)[0] - 1
        assert len(found) == len(truth) == n_cv, (len(found), len(truth), n_cv)
        px = frame.size
        out = np.empty_like(frame)
        r = {
            "primas": best_ns(lambda: primas.detect(frame, t)) / px,
            "ring": best_ns(lambda: primas.detect(frame, t, method="ring", floor=20)) / px,
            "cv fast": best_ns(lambda: opencv_fast(frame, t)) / px,
            "cv spag": best_ns(lambda: opencv_spaghetti(frame, t)) / px,
            "cv dflt": best_ns(lambda: opencv_default(frame, t)) / px,
            "count": best_ns(lambda: np.count_nonzero(frame >= t)) / px,
            "memcpy": best_ns(lambda: np.copyto(out, frame)) / px,
        }
        fastest_cv = min(r["cv fast"], r["cv spag"])
        print(
            f"{name:<30} " + " ".join(f"{r[k]:8.3f}n" for k in ["primas", "ring", "cv fast", "cv spag", "cv dflt", "count", "memcpy"])
            + f" {fastest_cv / r['primas']:14.1f}x {r['primas'] / r['count']:12.2f}x"
        )
    print("(ns per pixel; 'n' = ns; ring = primas.detect(method=\"ring\", floor=20), the line above passed along)")


if __name__ == "__main__":
    main()

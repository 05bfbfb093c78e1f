"""Detection on decoded camera frames: primas against OpenCV and OpenPTV (optv), one core.

The frames `primas detect` sees after decoding: 1280 x 1024, 8-bit, 30 marker spots of
radius 2-6 px rendered by the simulator (noise 2 grey levels, background 10, peak 200, edge
blur 0.5 px), so the true centres are known. Every contender gets the same frames and the
same threshold; time is the best of 7 batches per frame, accuracy the RMS per axis of the
matched centres against the truth (nearest within 1.5 px), over 20 frames.

  * primas: `primas.detect(frame, t, method="ring", floor=...)`, the firmware core's
    line-by-line pipeline `primas detect` runs (with Python's call overhead);
  * OpenCV: `cv2.threshold` + `cv2.connectedComponentsWithStats` (centroids of the binary
    blobs), the same + grey-weighted centres (`g - t`) from each blob's box in numpy, and
    `cv2.SimpleBlobDetector` tuned for bright round blobs;
  * optv 0.3.2: `target_recognition` (OpenPTV's segmentation; grey-weighted `g - t`,
    pixel origin at the first pixel's corner, so its centres are shifted by -0.5 px here).

Run: .venv/bin/python benchmarks/footage_vs_peers.py   (needs opencv-python-headless, optv)
"""

import time

import cv2
import numpy as np

import primas

cv2.setNumThreads(1)
W, H, N, T = 1280, 1024, 30, 60
FRAMES = 20


def best_s(f, min_batch_s=0.05):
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
    return best


def primas_ring(frame, floor):
    return primas.detect(frame, T, method="ring", floor=floor)[:, :2]


def cv_components(frame):
    _, binary = cv2.threshold(frame, T - 1, 255, cv2.THRESH_BINARY)
    n, _, stats, centroids = cv2.connectedComponentsWithStats(binary, connectivity=8)
    return centroids[1:]


def cv_components_grey(frame):
    _, binary = cv2.threshold(frame, T - 1, 255, cv2.THRESH_BINARY)
    n, labels, stats, _ = cv2.connectedComponentsWithStats(binary, connectivity=8)
    out = np.empty((n - 1, 2))
    for k in range(1, n):
        x, y, w, h = stats[k, :4]
        g = frame[y:y + h, x:x + w].astype(np.float64) - (T - 1)
        g[labels[y:y + h, x:x + w] != k] = 0
        s = g.sum()
        out[k - 1] = ((g.sum(axis=0) * np.arange(x, x + w)).sum() / s, (g.sum(axis=1) * np.arange(y, y + h)).sum() / s)
    return out


def blob_detector():
    p = cv2.SimpleBlobDetector_Params()
    p.filterByColor, p.blobColor = True, 255
    p.minThreshold, p.maxThreshold, p.thresholdStep = T - 1, 200, 20
    p.filterByArea, p.minArea, p.maxArea = True, 2, 10_000
    p.filterByCircularity = p.filterByConvexity = p.filterByInertia = False
    p.minDistBetweenBlobs = 3
    return cv2.SimpleBlobDetector_create(p)


def cv_blobs(detector, frame):
    return np.array([k.pt for k in detector.detect(frame)]).reshape(-1, 2)


def optv_setup():
    from optv.parameters import ControlParams, TargetParams

    cp = ControlParams(1)
    cp.set_image_size((W, H))
    tp = TargetParams(discont=255, gvthresh=[T - 1] * 4, pixel_count_bounds=(1, 10_000),
                      xsize_bounds=(1, 1000), ysize_bounds=(1, 1000), min_sum_grey=0)
    return cp, tp


def optv_targets(cp, tp, frame):
    from optv.segmentation import target_recognition

    targets = target_recognition(frame, tp, 0, cp)
    return np.array([t.pos() for t in targets]).reshape(-1, 2) - 0.5


def accuracy(found, truth):
    if len(found) == 0:
        return [], 0, 0
    d = np.linalg.norm(found[None, :, :] - truth[:, None, :], axis=2)
    nearest = d.argmin(axis=1)
    matched = d[np.arange(len(truth)), nearest] < 1.5
    errors = found[nearest[matched]] - truth[matched]
    return list(errors), int(matched.sum()), len(found) - int(matched.sum())


def main():
    try:
        import optv  # noqa: F401

        have_optv = True
    except ImportError:
        have_optv = False
        print("optv is not installed (pip install optv): its column is left out")
    print(f"primas {primas.__version__}, OpenCV {cv2.__version__}, numpy {np.__version__}; one thread; "
          f"{W} x {H} 8-bit, {N} markers of radius 2-6 px, threshold {T}, {FRAMES} frames")
    detector = blob_detector()
    contenders = {
        "primas ring": lambda f, floor: primas_ring(f, floor),
        "cv2 components (binary centroid)": lambda f, floor: cv_components(f),
        "cv2 components + grey centre": lambda f, floor: cv_components_grey(f),
        "cv2 SimpleBlobDetector": lambda f, floor: cv_blobs(detector, f),
    }
    if have_optv:
        cp, tp = optv_setup()
        contenders["optv target_recognition"] = lambda f, floor: optv_targets(cp, tp, f)
    times = {k: [] for k in contenders}
    errors = {k: [] for k in contenders}
    counts = {k: [0, 0] for k in contenders}
    for seed in range(FRAMES):
        frame, truth = primas.render_spots(W, H, N, radius=(2.0, 6.0), noise=2.0, seed=seed)
        floor = 10 + 5 * 3
        for name, f in contenders.items():
            found = f(frame, floor)
            e, matched, extra = accuracy(found, truth)
            errors[name] += e
            counts[name][0] += matched
            counts[name][1] += extra
            if seed < 5:
                times[name].append(best_s(lambda: f(frame, floor)))
    base = np.median(times["primas ring"])
    print(f"{'contender':<34} {'ms/frame':>9} {'frames/s':>9} {'× primas':>9} {'found':>7} {'extra':>6} {'RMS px':>8} {'max px':>8}")
    for name in contenders:
        t = np.median(times[name])
        e = np.array(errors[name]).reshape(-1, 2)
        rms = np.sqrt((e ** 2).mean()) if len(e) else float("nan")
        worst = np.abs(e).max() if len(e) else float("nan")
        print(f"{name:<34} {t * 1e3:9.3f} {1 / t:9.0f} {t / base:9.1f} {counts[name][0]:>4}/{N * FRAMES} {counts[name][1]:>6} {rms:8.4f} {worst:8.4f}")


if __name__ == "__main__":
    main()

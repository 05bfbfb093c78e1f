"""Why the grey-weighted centre (weights g − t) misses its goal on sharp spots, and what an
estimator that also weighs the dark ring around a marker would reach.

Renders spots with primas' own simulator (`primas.render_spots`), measures the firmware's
grey centre (`primas.detect(..., method="grey")`) and, beside it, a float reference of a
"ring" centre that the firmware does not have: weights max(g − background, 0) over the
marker's pixels dilated by one pixel (3 × 3). Threshold at 25 % of the peak above the
background, as in `cargo bench -p primas-firmware-core --bench centroid_accuracy` (which
prints the Cramér–Rao bound for the same spots).

Run: .venv/bin/python benchmarks/grey_centre_limits.py
"""

import numpy as np

import primas

BACKGROUND, PEAK = 10.0, 200.0
THRESHOLD = int(BACKGROUND + 0.25 * PEAK)


def dilate(mask):
    """3 × 3 dilation of a boolean image."""
    out = mask.copy()
    out[1:, :] |= mask[:-1, :]
    out[:-1, :] |= mask[1:, :]
    grown = out.copy()
    grown[:, 1:] |= out[:, :-1]
    grown[:, :-1] |= out[:, 1:]
    return grown


def ring_centre(image, truth, reach):
    """Centroid over the dilated bright pixels of the spot near `truth`, weights g − b."""
    x0, y0 = int(round(truth[0])) - reach, int(round(truth[1])) - reach
    window = image[y0:y0 + 2 * reach + 1, x0:x0 + 2 * reach + 1].astype(float)
    weights = np.clip(window - BACKGROUND, 0, None) * dilate(window >= THRESHOLD)
    ys, xs = np.mgrid[0:window.shape[0], 0:window.shape[1]]
    total = weights.sum()
    return x0 + (weights * xs).sum() / total, y0 + (weights * ys).sum() / total


def main():
    print("RMS error per axis (x), px; 400 spots per row; firmware grey centre vs float ring reference")
    print(f"{'blur':>5} {'radius':>6} {'noise':>5} {'grey (g - t)':>13} {'ring (g - b)':>13}")
    for blur in (0.5, 0.75, 1.0):
        for radius in (3.0, 5.0, 10.0):
            for noise in (0.0, 2.0, 4.0):
                image, truth = primas.render_spots(
                    1600, 800, 400, radius=(radius, radius + 1e-9), noise=noise, background=BACKGROUND, peak=PEAK,
                    blur=blur, seed=7)
                found = primas.detect(image, THRESHOLD, method="grey")
                grey, ring = [], []
                reach = int(radius + 4)
                for t in truth:
                    d = np.hypot(found[:, 0] - t[0], found[:, 1] - t[1])
                    inside = reach + 1 <= t[0] < image.shape[1] - reach - 1 and reach + 1 <= t[1] < image.shape[0] - reach - 1
                    # One spot per window: skip spots near the border or near another spot.
                    if not inside or d.min() > 1.0 or np.sort(d)[1] < 2 * reach + 2:
                        continue
                    grey.append(found[d.argmin(), 0] - t[0])
                    ring.append(ring_centre(image, t, reach)[0] - t[0])
                rms = lambda e: float(np.sqrt(np.mean(np.square(e))))  # noqa: E731
                print(f"{blur:5.2f} {radius:6.1f} {noise:5.1f} {rms(grey):13.4f} {rms(ring):13.4f}")


if __name__ == "__main__":
    main()

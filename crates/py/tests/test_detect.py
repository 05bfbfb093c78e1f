import numpy as np
import pytest

import primas


def test_detect_finds_rendered_spots():
    image, truth = primas.render_spots(604, 288, 30, radius=(3.0, 6.0), noise=2.0, seed=3)
    assert image.dtype == np.uint8 and image.shape == (288, 604) and truth.shape == (30, 2)
    # "edge" interpolates x edges only; its y is eq. 1's, weighted by run length.
    for method, tol in [("binary", 0.25), ("grey", 0.05), ("edge", 0.2)]:
        found = primas.detect(image, 60, method=method)
        assert found.shape == (30, 3)
        # Rows are emitted by last line: match each true centre to its nearest detection.
        d = np.linalg.norm(found[None, :, :2] - truth[:, None, :], axis=2)
        err = d.min(axis=1)
        assert (err < tol).all(), (method, err.max())
    assert (np.diff(found[:, 1]) > -15).all()  # roughly top-to-bottom


def _rms_error(found, truth):
    d = np.linalg.norm(found[None, :, :2] - truth[:, None, :], axis=2)
    nearest = found[d.argmin(axis=1), :2]
    keep = d.min(axis=1) < 1.0
    return np.sqrt(np.mean((nearest[keep] - truth[keep]) ** 2, axis=0)), keep.sum()


@pytest.mark.parametrize("blur", [0.5, 1.0])
def test_ring_centre_beats_the_threshold_weighted_one(blur):
    # Sharp spots pixel-lock the g − t centre; the ring (weights g − floor over the marker
    # and its dark neighbours) does not. Floor estimated from the image (background 10,
    # noise 2 → 20) or given.
    image, truth = primas.render_spots(1200, 600, 150, radius=(3.0, 3.0 + 1e-9), noise=2.0, blur=blur, seed=5)
    grey, n_grey = _rms_error(primas.detect(image, 60, method="grey"), truth)
    ring, n_ring = _rms_error(primas.detect(image, 60, method="ring"), truth)
    given, _ = _rms_error(primas.detect(image, 60, method="ring", floor=20), truth)
    assert n_grey == n_ring >= 140
    np.testing.assert_allclose(ring, given, rtol=1e-12)
    assert (ring < 0.009).all() and (ring < 0.9 * grey).all(), (ring, grey)
    if blur == 0.5:
        assert (ring < 0.5 * grey).all(), (ring, grey)
    # With the floor at the threshold there is no ring: the grey centre exactly.
    np.testing.assert_array_equal(primas.detect(image, 60, method="ring", floor=60), primas.detect(image, 60, method="grey"))
    with pytest.raises(ValueError, match="floor: 61"):
        primas.detect(image, 60, method="ring", floor=61)
    with pytest.raises(ValueError, match="only the ring"):
        primas.detect(image, 60, method="grey", floor=20)


def test_detect_16_bit_matches_8_bit_scaled():
    image, _ = primas.render_spots(200, 100, 8, radius=(3.0, 5.0), noise=0.0, seed=4)
    for method in ("grey", "ring"):
        a = primas.detect(image, 60, method=method)
        b = primas.detect(image.astype(np.uint16) * 256, 60 * 256, method=method)
        np.testing.assert_allclose(a, b, atol=2e-5)


@pytest.mark.parametrize("connectivity", [4, 8])
def test_detect_matches_opencv_components(connectivity):
    cv2 = pytest.importorskip("cv2")
    rng = np.random.default_rng(connectivity)
    for _ in range(50):
        image = (rng.random((60, 90)) < 0.3).astype(np.uint8) * 200
        ours = primas.detect(image, 100, connectivity=connectivity)
        n, _, stats, centroids = cv2.connectedComponentsWithStats(
            (image >= 100).astype(np.uint8), connectivity=connectivity, ltype=cv2.CV_32S)
        theirs = np.column_stack([centroids[1:], stats[1:, cv2.CC_STAT_AREA]])
        assert len(ours) == n - 1
        key = lambda a: np.lexsort((a[:, 2], np.round(a[:, 1], 6), np.round(a[:, 0], 6)))
        np.testing.assert_allclose(ours[key(ours)], theirs[key(theirs)], atol=1e-4)


@pytest.mark.parametrize(
    "args, message",
    [
        ((np.zeros((4, 4), np.float32), 10), "dtype float32"),
        ((np.zeros((4, 4, 3), np.uint8), 10), "2-D"),
        ((np.zeros((4, 4), np.uint8), 300), "threshold: 300"),
        ((np.zeros((0, 4), np.uint8), 10), "outside"),
        ((np.zeros((4, 5000), np.uint8), 10), "outside"),
        (([[1, 2], [3, 4]], 1), "2-D numpy array"),
    ],
)
def test_detect_rejects_bad_input(args, message):
    with pytest.raises(ValueError, match=message):
        primas.detect(*args)
    with pytest.raises(ValueError, match="method"):
        primas.detect(np.zeros((4, 4), np.uint8), 1, method="median")
    with pytest.raises(ValueError, match="connectivity"):
        primas.detect(np.zeros((4, 4), np.uint8), 1, connectivity=6)


def test_detect_empty_and_full_images():
    assert primas.detect(np.zeros((10, 10), np.uint8), 1).shape == (0, 3)
    full = primas.detect(np.full((10, 12), 255, np.uint8), 0)
    np.testing.assert_allclose(full, [[5.5, 4.5, 120]])

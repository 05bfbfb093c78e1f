import numpy as np
import pytest

import primas

cv2 = pytest.importorskip("cv2")


def test_detect_footage_on_an_image_folder(tmp_path):
    folder = tmp_path / "cam0"
    folder.mkdir()
    images = []
    for f in range(3):
        image, _ = primas.render_spots(604, 288, 20, radius=(3.0, 6.0), noise=2.0, seed=10 + f)
        images.append(image)
        # Named as OpenPTV names frames: recognised by content, not by extension.
        assert cv2.imwrite(str(folder / f"frame.{10001 + f}.png"), image)
        (folder / f"frame.{10001 + f}.png").rename(folder / f"cam1.{10001 + f}")
    (folder / "notes.txt").write_text("not an image")
    frames = primas.detect_footage([str(folder)], threshold="60", method_name="grey")
    assert len(frames) == 1 and len(frames[0]) == 3
    for found, image in zip(frames[0], images):
        assert found.shape[1] == 4
        ours = primas.detect(image, 60, method="grey")
        np.testing.assert_allclose(found[:, :3], ours, atol=1e-12)
    # auto threshold: the same spots, and the area filter drops the small ones.
    auto = primas.detect_footage([str(folder)], min_area=30, frames=1)
    assert len(auto[0]) == 1 and (auto[0][0][:, 2] >= 30).all() and len(auto[0][0]) > 0


def test_detect_footage_names_bad_sources(tmp_path):
    with pytest.raises(ValueError, match="camera 0.*no such file"):
        primas.detect_footage([str(tmp_path / "missing")])
    with pytest.raises(ValueError, match="threshold"):
        primas.detect_footage([str(tmp_path)], threshold="bright")
    with pytest.raises(ValueError, match="holds no images"):
        primas.detect_footage([str(tmp_path)])

"""Calibrate cameras from a wand recording in Python: the wand found in each camera's raw
centres, then the paper's stick calibration (eq. 8) with no initial exteriors.

    python examples/wand_from_recording.py [REC.mcap INTERIORS.json]

`INTERIORS.json` gives each camera's interior (any camera file primas reads: OpenCV,
anipose, easyWand profile, …); only the first camera's exterior is used (it defines the
world frame). Without arguments the virtual box records a wand first and its true cameras
give the interiors. The command line does the same in one step:
`primas calibrate REC.mcap --method wand --wand 0,0.2,0.5 --interior INTERIORS.json --out cameras.json`.
"""

import json
import sys
from pathlib import Path

import numpy as np
from mcap.reader import make_reader

import primas
from common import simulated_recording

WAND = [0.0, 0.2, 0.5]  # marker positions along the wand, metres


def wand_observations(path: Path, cameras: int) -> np.ndarray:
    """(F, C, 3, 2) wand marker centres in wand order, NaN where not found."""
    frames = []
    with open(path, "rb") as f:
        for _schema, _channel, message in make_reader(f).iter_messages(topics=["/primas/centres"]):
            frame = json.loads(message.data)
            views = np.full((cameras, len(WAND), 2), np.nan)
            for c, camera in enumerate(frame["cameras"]):
                if camera is None or len(camera["markers"]) < len(WAND):
                    continue
                points = np.array(camera["markers"], dtype=float)[:, :3]  # x, y, area
                found = primas.find_wand(points, WAND)
                if found is not None:
                    views[c] = found
            frames.append(views)
    return np.array(frames)


def main() -> None:
    if len(sys.argv) > 2:
        recording, interiors = Path(sys.argv[1]), primas.load_cameras(sys.argv[2])
    else:
        recording = simulated_recording("wand", Path("example-output"), 600)
        interiors = primas.load_cameras(recording.parent / "truth" / "true-cameras.json")
    # Only the reference camera's exterior is kept; the others are found by the calibration.
    start = [interiors[0]] + [primas.Camera(c.width, c.height, c.K, c.dist, [0, 0, 0], [0, 0, 0]) for c in interiors[1:]]
    observations = wand_observations(recording, len(start))
    seen = np.isfinite(observations[..., 0, 0]).sum(axis=0)
    print(f"{recording}: {len(observations)} frames; wand found in {seen.tolist()} views per camera")
    result = primas.calibrate_wand(start, observations, WAND)
    mean, std = result.wand_length
    print(f"wand length {1e3 * mean:.2f} ± {1e3 * std:.2f} mm, wand score {result.wand_score:.3f} "
          f"(Argus/easyWand call ≤ 1 good); {result.frames_used} frames used")
    for c, (camera, rms) in enumerate(zip(result.cameras, result.rms)):
        print(f"  camera {c}: RMS {rms:.3f} px, centre {np.round(camera.centre, 3).tolist()} m")
    primas.save_cameras("wand-cameras.json", result.cameras)
    print("wrote wand-cameras.json")


if __name__ == "__main__":
    main()

"""PRIMAS optical 3D motion measurement.

The camera model follows OpenCV's conventions: ``X_cam = R @ X + t`` with ``R`` from the
rotation vector ``rvec``, ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`` and
``dist = [k1, k2, p1, p2, k3]``. The centre of the pixel in row r, column c is at
(x, y) = (c, r). The same model and code run in the Rust crates and the ``primas`` CLI;
``detect`` runs the firmware's own marker code.
"""

from ._primas import (
    Camera,
    MarkerSet,
    PlateCalibration,
    calibrate_plate,
    WandCalibration,
    calibrate_single_marker,
    calibrate_wand,
    correspond,
    find_wand,
    set_world_frame,
    Reconstruction,
    __version__,
    detect,
    detect_footage,
    identify_plate,
    label,
    link_particles,
    load_cameras,
    reconstruct,
    refine_body,
    render_spots,
    resect,
    rigid_body_poses,
    save_cameras,
    sim_walk,
    triangulate,
)

__all__ = [
    "Camera",
    "MarkerSet",
    "PlateCalibration",
    "calibrate_plate",
    "WandCalibration",
    "calibrate_single_marker",
    "calibrate_wand",
    "correspond",
    "find_wand",
    "set_world_frame",
    "Reconstruction",
    "detect",
    "detect_footage",
    "identify_plate",
    "label",
    "link_particles",
    "load_cameras",
    "reconstruct",
    "refine_body",
    "render_spots",
    "resect",
    "rigid_body_poses",
    "save_cameras",
    "sim_walk",
    "triangulate",
    "__version__",
]

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union, overload

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike

class Camera:
    """A calibrated camera in OpenCV's conventions.

    ``X_cam = R @ X + t`` with ``R`` from ``rvec``; ``K = [[fx, s, cx], [0, fy, cy], [0, 0, 1]]``
    (the skew ``s`` almost always 0; calibration keeps it); ``dist = [k1, k2, p1, p2, k3]`` (0, 2, 4 or 5 values),
    or OpenCV's rational model ``[k1, k2, p1, p2, k3, k4, k5, k6]`` (8; wide-angle lenses); a longer
    OpenCV vector is accepted when its thin-prism and tilt terms are zero. Two coefficients select
    the paper's radial-2 model. ``fisheye=True``: ``cv2.fisheye``'s model, ``dist = [k1, k2, k3,
    k4]`` (anipose's ``fisheye = true``).
    """

    def __init__(
        self,
        width: int,
        height: int,
        K: ArrayLike,
        dist: ArrayLike,
        rvec: ArrayLike,
        tvec: ArrayLike,
        name: Optional[str] = None,
        fisheye: bool = False,
    ) -> None: ...
    def project(self, points: ArrayLike) -> npt.NDArray[np.float64]:
        """World points (N, 3) → pixels (N, 2); NaN rows for points not in front of the camera."""
    @property
    def K(self) -> npt.NDArray[np.float64]: ...
    @property
    def distortion_centre(self) -> tuple[float, float]:
        """Normalised (x', y') the distortion is centred on: (0, 0), the principal point, unless
        the camera came from a file that distorts elsewhere (OpenPTV: the sensor centre)."""
    @property
    def dist(self) -> npt.NDArray[np.float64]: ...
    @property
    def rvec(self) -> npt.NDArray[np.float64]: ...
    @property
    def tvec(self) -> npt.NDArray[np.float64]: ...
    @property
    def R(self) -> npt.NDArray[np.float64]: ...
    @property
    def centre(self) -> npt.NDArray[np.float64]:
        """Projection centre in world coordinates (the paper's Xcr)."""
    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def name(self) -> str: ...
    @property
    def window(self) -> Optional[dict]:
        """The flat refractive window the camera looks through (the multimedia model), or None:
        ``normal`` (unit, towards the camera), ``distance`` (of its object-side surface from the
        origin along the normal), ``thickness``, ``n_camera``, ``n_window``, ``n_object``."""
    def with_window(
        self,
        normal: ArrayLike,
        distance: float,
        thickness: float,
        n_camera: float = 1.0,
        n_window: float = 1.49,
        n_object: float = 1.333,
    ) -> "Camera":
        """This camera looking through a flat window (glass wall of a water tank)."""
    @property
    def distortion_model(self) -> str:
        """"radial2", "brown-conrady", "rational" (OpenCV's eight) or "fisheye" (cv2.fisheye's four)."""
    @property
    def residual_rms_px(self) -> Optional[float]: ...

def save_cameras(path: Union[str, PathLike[str]], cameras: Sequence[Camera], format: str = "primas") -> None:
    """Write cameras as "primas" (JSON, "primas-cameras/1"), "opencv-yaml", "opencv-xml" (cv2.FileStorage),
    "anipose" (calibration.toml), "dlt" (easyWand/DLTdv/Argus *_dltCoefs.csv) or "easywand-profile"; what the
    format cannot hold comes as a UserWarning."""

def load_cameras(
    path: Union[str, PathLike[str]],
    format: Optional[str] = None,
    image_sizes: Optional[Sequence[tuple[int, int]]] = None,
) -> list[Camera]:
    """Read cameras from a primas, OpenCV (YAML/XML), anipose (.toml), Qualisys (.qca), OpenPTV (.ori, ptv.par),
    DLT-11 (*_dltCoefs.csv; needs image_sizes, one for all cameras or one each) or easyWand-profile file, the format
    guessed from the name and content unless given. What the file holds that primas does not model (refraction,
    residuals in mm, DLT's missing distortion) comes as a UserWarning; a bad file raises ValueError naming the file,
    the field and the problem."""

def detect_footage(
    sources: list[str],
    threshold: str = "auto",
    method_name: str = "ring",
    connectivity: int = 8,
    floor: Optional[int] = None,
    highpass: Optional[int] = None,
    min_area: int = 1,
    max_area: Optional[int] = None,
    max_aspect: Optional[float] = None,
    saturated: str = "keep",
    channel: str = "luminance",
    frames: Optional[int] = None,
) -> list[list[npt.NDArray[np.float64]]]:
    """The box's detection on camera footage, as ``primas detect`` runs it.

    ``sources``: one per camera, each a folder of images (recognised by content), a glob,
    an image or video file, or a live stream ffmpeg opens (``v4l2:/dev/video0``,
    ``udp://…``). ``threshold``: a grey level as a string (``"60"``), ``"auto"`` (the
    background median plus 6 robust noise levels) or ``"auto:K"``. ``highpass``: subtract
    the local mean of this half-width first (OpenPTV's filter). Returns, per camera and per
    frame, an (N, 4) float64 array of ``x, y, area, flags`` (pixels, OpenCV's convention;
    flags: 1 border, 2 saturated, 4 merged, 8 incomplete). A bad source or frame raises
    ``ValueError`` naming the camera, file and frame.
    """
    ...

def detect(
    image: npt.NDArray[Union[np.uint8, np.uint16]],
    threshold: int,
    method: str = "binary",
    connectivity: int = 8,
    floor: Optional[int] = None,
) -> npt.NDArray[np.float64]:
    """Marker centres of a grey image, computed by the firmware's code.

    Returns (N, 3) float64 rows ``x, y, area`` (pixels; OpenCV's pixel convention), in the
    order the firmware emits them (by the last line of each marker). ``method``: "binary"
    (the paper's eq. 1), "grey" (weights = grey − threshold), "edge" (eq. 1 with edges
    interpolated to the threshold crossing) or "ring" (weights = grey − ``floor`` over the
    marker and its one-pixel ring of dark neighbours: not pixel-locked on sharp spots, the
    most accurate). ``floor`` (ring only, 0..=threshold): by default the image's median plus
    five noise levels (1.4826 × MAD) or a fifth of the way to the threshold, whichever is
    more. ``connectivity``: 8 or 4.
    """

def render_spots(
    width: int,
    height: int,
    n: int,
    radius: tuple[float, float] = (1.5, 6.0),
    aspect: float = 1.0,
    noise: float = 2.0,
    background: float = 10.0,
    peak: float = 200.0,
    blur: float = 0.5,
    bits: int = 8,
    seed: int = 0,
) -> tuple[npt.NDArray[Union[np.uint8, np.uint16]], npt.NDArray[np.float64]]:
    """Render ``n`` marker spots with the simulator: (image, true centres (n, 2))."""

def triangulate(
    cameras: Sequence[Camera],
    points: ArrayLike,
    return_std: bool = False,
    sigma: Optional[float] = None,
    return_status: bool = False,
    method: str = "reprojection",
):
    """Triangulate (C, N, 2) observed centres (NaN where unseen) → (N, 3) float64.

    The paper's DLT (eq. 6) and linear least squares (eq. 7) on undistorted centres, then
    Gauss–Newton on the reprojection error; through a camera's refractive window the start is
    the rays' least-squares intersection. ``method="midpoints"`` gives OpenPTV's estimate
    instead (the mean of the pairwise ray midpoints; std NaN), to compare with it. NaN rows where fewer than two cameras saw a point
    or the geometry is degenerate. ``return_std=True`` adds (N, 3) standard deviations for a
    centroid noise of ``sigma`` px (default: each camera's calibration residual, else 0.1);
    ``return_status=True`` adds a list of reason codes ("ok", "too-few-views",
    "parallel-rays", "behind-camera", "undistortion", "degenerate").
    """

def correspond(
    cameras: Sequence[Camera],
    centres: Sequence[ArrayLike],
    epipolar_tol_px: float = 1.0,
    reprojection_tol_px: float = 1.0,
    volume: Optional[ArrayLike] = None,
    threads: int = 1,
    blobs: Optional[Sequence[ArrayLike]] = None,
    min_views: int = 2,
) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Match one frame's centres across cameras (no tracking) and triangulate them.

    ``centres[c]`` is camera c's (n, 2) array. Candidates pair up within ``epipolar_tol_px``
    of each other's epipolar line — through a refractive window its epipolar *curve* (the
    ray in the object medium clipped to ``volume``, ``[[xmin, ymin, zmin], [xmax, ymax,
    zmax]]``, sampled and projected) — and every view reprojects within
    ``reprojection_tol_px``; with straight rays no point is made outside ``volume``. Returns ``(points (N, 3), views (N, C))``: each point and per
    camera the index of its centre, −1 where the camera has none (OpenPTV's ``rt_is``).
    ``threads`` > 1 (at most 256) spreads a frame of 1,000 centres or more over that many
    threads: the same matches as one thread. ``blobs[c]``, camera c's (n, 4) array of each
    centre's pixels, width, height and summed grey value (OpenPTV's ``n nx ny sumg``), ranks
    the candidates through windows as OpenPTV does: by their images' likeness and brightness
    over their epipolar distances. ``min_views``: the fewest views of a point (OpenPTV's
    ``allCam_flag``: every camera); candidates of fewer are not taken, and the larger points
    are those of the full search. Below 2 or above the cameras is a ``ValueError``.
    """

def correspond_frames(
    cameras: Sequence[Camera],
    frames: Sequence[Sequence[ArrayLike]],
    epipolar_tol_px: float = 1.0,
    reprojection_tol_px: float = 1.0,
    volume: Optional[ArrayLike] = None,
    threads: int = 1,
    blobs: Optional[Sequence[Sequence[ArrayLike]]] = None,
    min_views: int = 2,
) -> List[Tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]]:
    """``correspond`` over a recording: ``frames[f]`` is frame f's per-camera centres
    (``blobs[f]`` its blobs). Frames are matched ``threads`` at a time (at most 256), one
    thread each, as ``primas reconstruct --particles --threads`` matches them. Returns one
    ``(points, views)`` a frame, each what ``correspond`` gives for that frame; an error names
    the frame (``frames[3]: centres[1]: ...``).
    """

def link_particles(
    frames: Sequence[ArrayLike],
    max_step: float,
    max_change: float,
    bridge_gaps: int = 0,
) -> List[npt.NDArray[np.uint64]]:
    """Link dense particles in a flow into tracks: ``frames[f]`` is frame f's (n, 3) points.

    A particle's first step ``a → b`` is taken only where a point of the frame after lies
    within ``max_change`` of its straight continuation ``2b − a`` (the straightest triples
    first, as OpenPTV's tracker does); a track then takes the point nearest its
    constant-velocity prediction, within ``max_change``. ``max_step`` bounds a step (OpenPTV's
    search box), ``max_change`` its change between frames (OpenPTV's ``dacc``), in the points'
    units. With ``bridge_gaps`` g (``True``: 1) a moving particle missing from up to g frames
    carries on after them (missing from k, to the point nearest its position k + 1 steps on,
    within (k + 2) × ``max_change``; MyPTV's ``max_dt``; at most 100). Returns one uint64 array of track
    ids per frame, one id per point.
    """

def read_openptv_parameters(path: Union[str, PathLike]) -> Dict[str, Any]:
    """An OpenPTV project's search settings (``criteria.par``, ``track.par``, ``ptv.par``'s
    pitch) from its ``parameters/`` folder, the project, or a file in the folder, keyed by the
    arguments they are for: ``epipolar_tol_px``, ``volume`` (2, 3) in metres and ``min_views``
    (every camera with ``ptv.par``'s ``allCam_flag``, else 2) for ``correspond``, ``max_step`` and ``max_change`` in metres for ``link_particles``; ``notes``
    says what was read and what is not used. A bad file raises ``ValueError`` naming the line."""

def read_targets(
    path: Union[str, PathLike],
) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Read an OpenPTV ``_targets`` file (its detections of one camera and frame).

    Returns ``(pixels (n, 2), blobs (n, 4), points (n,) int64)``: each target's centre, in
    primas' pixels (the file's less 0.5: OpenPTV counts from the first pixel's corner, primas
    from its centre, and ``load_cameras`` converts OpenPTV's cameras alike); its pixels,
    width, height and summed grey value (OpenPTV's ``n nx ny sumg``, what
    ``correspond(blobs=...)`` ranks by); and the row of the ``rt_is`` point it belongs to
    (-1: none), in the file's order. A bad file raises ``ValueError`` naming the line.
    """

def read_rt_is(path: Union[str, PathLike]) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Read an OpenPTV ``rt_is`` file (its 3D points of one frame).

    Returns ``(points (n, 3) in mm, targets (n, C) int64)``: each point and, per camera, the
    row of its target in that camera's ``_targets`` file (-1: not seen), the shape
    ``correspond`` returns (whose points are in metres).
    """

def write_rt_is(path: Union[str, PathLike], points: ArrayLike, targets: ArrayLike) -> None:
    """Write an OpenPTV ``rt_is`` file: ``points`` (n, 3) in mm, ``targets`` (n, C) rows of
    each camera's ``_targets`` (-1: not seen); the points numbered from 1, as OpenPTV does."""

def read_ptv_is(
    path: Union[str, PathLike],
) -> Tuple[npt.NDArray[np.int64], npt.NDArray[np.int64], npt.NDArray[np.float64]]:
    """Read an OpenPTV ``ptv_is`` file (its tracker's result for one frame).

    Returns ``(prev (n,), next (n,), points (n, 3) in mm)``: each particle's row in the
    previous and the next frame's file (-1: no link; OpenPTV writes -2 for no next).
    """

def write_ptv_is(path: Union[str, PathLike], prev: ArrayLike, next: ArrayLike, points: ArrayLike) -> None:
    """Write an OpenPTV ``ptv_is`` file: each particle's ``prev`` and ``next`` rows (negative:
    no link, written -1 and -2 as OpenPTV writes them) and its ``points`` (n, 3) in mm."""

def refine_body(
    cameras: Sequence[Camera],
    object_points: ArrayLike,
    image_points: Sequence[ArrayLike],
    distortion: str = "radial2",
    fixed: Sequence[str] = (),
    refine_window: bool = False,
    refine_object_index: bool = False,
) -> PlateCalibration:
    """Refine cameras that see a 3-D calibration body in the world frame.

    ``object_points`` (M, 3); ``image_points`` a list over cameras of (M, 2) pixels, NaN rows
    where a camera does not see a point. Exterior, interior (less ``fixed``: "fx", "cx", …) and
    distortion ("radial2" or "brown-conrady") through each camera's refractive window;
    ``refine_window`` estimates each window's position along its normal too, one for the
    cameras behind one glass (weakly determined from one view: see ``std``),
    ``refine_object_index`` the object medium's
    refractive index (one for every camera with a window; its std under "n_object").
    """

def resect(camera: Camera, object_points: ArrayLike, image_points: ArrayLike) -> Camera:
    """``camera`` placed from four or more body points it sees ((N, 3) and (N, 2) pixels),
    interior and window kept, no starting orientation needed (OpenPTV's four clicked points)."""

class Reconstruction:
    @property
    def points(self) -> npt.NDArray[np.float64]:
        """(F, T, 3): track T's position in frame F, NaN where not seen."""
    @property
    def track_ids(self) -> npt.NDArray[np.uint64]: ...
    @property
    def centres_used(self) -> npt.NDArray[np.uint64]: ...
    @property
    def centres_unused(self) -> npt.NDArray[np.uint64]: ...

def reconstruct(
    cameras: Sequence[Camera],
    frames: Sequence[Sequence[ArrayLike]],
    rate_hz: float = 100.0,
    sigma: Optional[float] = None,
    max_gap: int = 10,
    threads: int = 1,
    min_views: int = 2,
) -> Reconstruction:
    """Correspondence, triangulation and tracking of unlabeled centres.

    ``frames[f][c]`` is camera c's (n, 2) array of centres in frame f. ``threads`` > 1 runs
    each frame of 1,000 centres or more on that many threads: the same tracks, bit for bit.
    ``min_views``: the fewest cameras a point is seen by (a rig's "minimum cameras"); below 2
    or above the cameras is a ``ValueError``.
    """

def sim_walk(
    cameras: int = 6, frames: int = 1000, noise: float = 0.1, seed: int = 1, people: int = 1, hands: bool = False
) -> dict:
    """The simulator's walking person (30 markers) seen by a ring of PRIMAS cameras; with
    ``people`` (1–8) a group on two lanes (markers "P1:LFHD", …), with ``hands`` nine
    markers more on each hand, 1.7 cm apart.

    Keys: "cameras" (true cameras), "frames" (frames[f][c] = (n, 2) centres), "labels"
    (frames' ground-truth marker indices), "truth" ((F, M, 3) positions in metres),
    "names" (the M marker names, the columns of "truth").
    """

class MarkerSet:
    """Named markers, their links (pairs whose distance stays within a range) and rigid
    segments (bodies); the file ``primas markerset create`` writes."""
    @staticmethod
    def learn(
        names: Sequence[str],
        trajectories: ArrayLike,
        name: str = "markerset",
        rigid_sd: float = 0.003,
        max_link_range: float = 0.06,
    ) -> MarkerSet:
        """From a labelled trial: (F, M, 3) metres, NaN where unseen, column m = names[m]."""
    @staticmethod
    def load(path: Union[str, PathLike]) -> MarkerSet: ...
    @staticmethod
    def from_json(text: str) -> MarkerSet: ...
    def to_json(self) -> str: ...
    def save(self, path: Union[str, PathLike]) -> None: ...
    @property
    def markers(self) -> list[str]: ...
    @property
    def segments(self) -> list[dict]:
        """``{name, markers, positions (K, 3), tolerance}`` per rigid segment."""
    @property
    def link_count(self) -> int: ...

def label(
    markerset: MarkerSet, points: ArrayLike, margin: float = 0.005
) -> tuple[npt.NDArray[np.float64], npt.NDArray[np.int64]]:
    """Names tracked points: ``points`` (F, T, 3) as ``Reconstruction.points``. Returns
    (F, M, 3) positions per marker of the set (NaN where unseen or not labelled) and (F, M)
    the track each came from (-1 for none)."""

def rigid_body_poses(markerset: MarkerSet, labelled: ArrayLike, sigma: Optional[float] = None) -> dict:
    """Per rigid segment: ``position`` (F, 3), ``rotation`` (F, 3, 3), ``quaternion_xyzw``,
    ``euler_xyz_deg``, ``rms``, ``markers_used``, ``position_sd``, ``rotation_sd_deg``;
    NaN where fewer than 3 of its markers are seen. ``sigma``: each marker's SD (m)."""

class PlateCalibration:
    @property
    def cameras(self) -> list[Camera]: ...
    @property
    def rms(self) -> list[float]:
        """RMS reprojection distance per camera, px (as OpenCV reports it)."""
    @property
    def poses(self) -> list[tuple[npt.NDArray[np.float64], npt.NDArray[np.float64]]]: ...
    @property
    def std(self) -> list[dict[str, float]]:
        """Per camera: fx, fy, cx, cy, k1, k2 (p1, p2, k3), rx, ry, rz, tx, ty, tz."""
    @property
    def iterations(self) -> int: ...
    @property
    def cost_history(self) -> list[float]: ...

def calibrate_plate(
    object_points: ArrayLike,
    image_points: Sequence[Sequence[ArrayLike]],
    image_size: Union[tuple[int, int], Sequence[tuple[int, int]]],
    distortion: str = "radial2",
    fixed: Sequence[str] = (),
) -> PlateCalibration:
    """Plate (SMAC) calibration of one or more cameras from an automatic start.

    ``object_points`` (M, 3): a plate (z = 0) or a 3-D calibration body (each view then needs
    six or more points); ``image_points[c][p]`` (M, 2) with NaN rows for
    markers camera c did not see in pose p. ``distortion``: "radial2", "brown-conrady",
    "rational" (OpenCV's eight) or "fisheye" (``cv2.fisheye``'s four).
    ``fixed``: interior parameters held at their linear start ("fx", "fy", "cx", "cy", "k1", …).
    """

def identify_plate(points: ArrayLike, plate) -> Optional[npt.NDArray[np.float64]]:
    """Find the plate among one view's unlabeled centres.

    ``points`` (N, 3) rows ``x, y, area`` (as ``detect`` returns them); ``plate`` is
    ``(rows, cols)`` or the (M, 3) object points of a row-major grid whose marker 0 is the
    larger orientation marker. Returns (M, 2) pixels in plate order with NaN rows for markers
    not found, or None when no plate is found (at least 3/4 of it must be seen).
    """

class WandCalibration:
    @property
    def cameras(self) -> list[Camera]:
        """Calibrated cameras; the world frame is the reference camera's, as given."""
    @property
    def rms(self) -> list[float]:
        """RMS reprojection distance per camera, px (as OpenCV reports it)."""
    @property
    def wand_length(self) -> Optional[tuple[float, float]]:
        """(mean, std) of the first-to-last marker distance, triangulated frame by frame."""
    @property
    def wand_positions(self) -> list[float]:
        """Marker positions along the wand, with estimates for those given as NaN."""
    @property
    def wand_score(self) -> Optional[float]:
        """Argus/easyWand's wand score, 100 * std / mean (<= 1 is good)."""
    @property
    def frames_used(self) -> int: ...
    @property
    def frames_solved(self) -> int: ...
    @property
    def frames_dropped(self) -> int: ...
    @property
    def frames_downweighted(self) -> int: ...
    @property
    def outliers(self) -> list[int]: ...
    @property
    def swapped(self) -> list[tuple[int, int]]: ...
    @property
    def outlier_threshold_px(self) -> list[float]: ...
    @property
    def scale_known(self) -> bool: ...
    @property
    def std(self) -> list[dict[str, float]]:
        """Per camera: rx, ry, rz, tx, ty, tz (and the interior ones when refined)."""
    @property
    def centre_std(self) -> npt.NDArray[np.float64]:
        """(C, 3) standard deviation of each projection centre (zero for the reference)."""
    @property
    def sticks(self) -> npt.NDArray[np.float64]:
        """(F, 2, 3) first marker and unit direction per frame (eq. 8); NaN if unused."""
    @property
    def iterations(self) -> int: ...
    @property
    def cost_history(self) -> list[float]: ...

def calibrate_wand(
    cameras: Sequence[Camera],
    observations: ArrayLike,
    wand: ArrayLike,
    reference_camera: int = 0,
    refine_interior: bool = False,
    loss: str = "huber",
    loss_scale: float = 1.0,
    unordered: bool = False,
    start: str = "automatic",
    max_iterations: int = 300,
    inlier_threshold_px: Optional[float] = None,
    fixed_aspect: bool = False,
    interior_groups: Optional[Sequence[int]] = None,
    refine_window: bool = False,
    refine_object_index: bool = False,
    fixed: Sequence[str] = (),
) -> WandCalibration:
    """Stick (wand) calibration (paper eq. 8) from an automatic start.

    ``observations`` (F, C, K, 2) labelled marker centres, NaN where unseen; ``wand`` (K,)
    marker positions along the stick in metres, NaN for one to estimate. Interiors are known unless
    ``refine_interior``; the reference camera keeps its exterior. ``loss``: "huber",
    "cauchy" or "linear", scale ``loss_scale`` px. ``unordered``: a two-marker wand whose
    ends are labelled arbitrarily per view. ``start="given"`` refines the given exteriors;
    ``max_iterations=0`` returns the start itself. ``inlier_threshold_px``: the start's
    inlier distance (default: read from the data). ``fixed_aspect``: one focal length per
    camera (fy moves with fx, as easyWand refines it); ``interior_groups``: a label per
    camera, cameras with the same label share their interior (one camera model); both
    imply ``refine_interior``. Through refractive windows, ``refine_window``: the glass's
    position along its normal too, one for the cameras behind one glass (its std under
    "window"); ``refine_object_index``: the object medium's index, one for every window (its
    std under "n_object"). ``fixed``: interior parameters held when interiors are refined
    ("cx", "k3", "k4", …; e.g. a rational model's denominator).
    """

def calibrate_single_marker(
    cameras: Sequence[Camera],
    observations: ArrayLike,
    reference_camera: int = 0,
    known_length: Optional[tuple[int, int, float]] = None,
    refine_interior: bool = False,
    loss: str = "huber",
    loss_scale: float = 1.0,
    start: str = "automatic",
    max_iterations: int = 300,
    inlier_threshold_px: Optional[float] = None,
    fixed_aspect: bool = False,
    interior_groups: Optional[Sequence[int]] = None,
    fixed: Sequence[str] = (),
) -> WandCalibration:
    """Exterior orientations from one marker at unknown positions, ``observations`` (F, C, 2).

    ``known_length=(frame_a, frame_b, metres)`` sets the scale; otherwise it is arbitrary.
    ``refine_interior``, ``fixed_aspect``, ``interior_groups`` and ``fixed`` (interior
    parameters held, e.g. ``("k4", "k5", "k6")``) as for ``calibrate_wand``.
    """

def find_wand(points: ArrayLike, wand: ArrayLike) -> Optional[npt.NDArray[np.float64]]:
    """The wand among one view's unlabeled centres: (K, 2) in wand order, or None."""

def set_world_frame(
    cameras: Sequence[Camera], measured: ArrayLike, design: ArrayLike
) -> tuple[list[Camera], float]:
    """Move cameras into the frame of ``design`` points (N >= 3) measured as ``measured``."""

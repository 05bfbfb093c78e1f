from os import PathLike
from typing import Optional, Sequence, Union, overload

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike

class Camera:
    """A calibrated camera in OpenCV's conventions.

    ``X_cam = R @ X + t`` with ``R`` from ``rvec``; ``K = [[fx, 0, cx], [0, fy, cy], [0, 0, 1]]``
    (no skew); ``dist = [k1, k2, p1, p2, k3]`` (0, 2, 4 or 5 values; a longer OpenCV vector is
    accepted when its extra terms are zero). Two coefficients select the paper's radial-2 model.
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
    ) -> None: ...
    def project(self, points: ArrayLike) -> npt.NDArray[np.float64]:
        """World points (N, 3) → pixels (N, 2); NaN rows for points not in front of the camera."""
    @property
    def K(self) -> npt.NDArray[np.float64]: ...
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
    def distortion_model(self) -> str:
        """"radial2" or "brown-conrady"."""
    @property
    def residual_rms_px(self) -> Optional[float]: ...

def save_cameras(path: Union[str, PathLike[str]], cameras: Sequence[Camera]) -> None:
    """Write a camera file (JSON, format "primas-cameras/1")."""

def load_cameras(path: Union[str, PathLike[str]]) -> list[Camera]:
    """Read a camera file; a bad file raises ValueError naming the file, the field and the problem."""

"""The in-memory recording: marker trajectories and what describes them."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .errors import InputError

#: Coordinates per marker sample.
XYZ = 3


@dataclass
class Motion:
    """A motion-capture recording.

    Attributes
    ----------
    points
        (F, P, 3) float64 array of marker positions in millimetres; NaN marks a
        missing sample.
    labels
        P marker labels, kept verbatim (they may repeat or be empty).
    rate
        Frame rate in Hz.
    first_frame
        Index of the first frame in the original recording (C3D header).
    units
        Length unit of the source file (``"mm"``, ``"m"``, ...); files written back
        use it, the arrays here are always in millimetres.
    extras
        Data other than points carried from the source (analog channels, C3D
        parameters); see :mod:`bstcodec.extras`. ``None`` when there is none.
    """

    points: np.ndarray
    labels: list[str]
    rate: float
    first_frame: int = 0
    units: str = "mm"
    extras: object | None = field(default=None, repr=False)

    def __post_init__(self) -> None:
        try:
            self.points = np.asarray(self.points, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise InputError(f"points must be an (F, P, 3) array of numbers ({exc})") from exc
        if self.points.ndim != 3 or self.points.shape[2] != XYZ:
            raise InputError(f"points must be an (F, P, 3) array, got shape {self.points.shape}")
        self.labels = [str(label) for label in self.labels]
        if len(self.labels) != self.points.shape[1]:
            raise InputError(f"{len(self.labels)} labels for {self.points.shape[1]} markers")
        rate = float(self.rate)
        if not math.isfinite(rate) or rate <= 0:
            raise InputError(f"frame rate must be positive and finite, got {self.rate!r}")
        self.rate = rate
        self.first_frame = int(self.first_frame)

    @property
    def n_frames(self) -> int:
        """Number of frames F."""
        return self.points.shape[0]

    @property
    def n_markers(self) -> int:
        """Number of markers P."""
        return self.points.shape[1]

    def valid(self) -> np.ndarray:
        """Return the (F, P) validity mask (see :func:`valid_mask`)."""
        return valid_mask(self.points)


def valid_mask(points: np.ndarray) -> np.ndarray:
    """Return the (F, P) mask of valid samples.

    A sample is missing when any coordinate is NaN or when it is exactly
    (0, 0, 0), which some systems write for an occluded marker.
    """
    return finite_samples(points) & ~_all_xyz(points == 0)


def finite_samples(points: np.ndarray) -> np.ndarray:
    """(F, P) mask of the samples whose three coordinates are finite."""
    return _all_xyz(np.isfinite(points))


def _all_xyz(flags: np.ndarray) -> np.ndarray:
    """``flags.all(axis=2)`` for (F, P, 3) booleans (a reduction over an axis of 3 is several times slower)."""
    return flags[..., 0] & flags[..., 1] & flags[..., 2]


def squared_distances(reference: np.ndarray, decoded: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    """Squared Euclidean distance of each valid (frame, marker) sample of ``reference`` (F, P, 3)."""
    from .model.kernels import point_distances

    reference = np.asarray(reference)
    if reference.ndim != 3 or reference.shape[2] != XYZ:
        raise ValueError(f"expected (frames, markers, 3) points, got shape {reference.shape}")
    decoded = np.broadcast_to(np.asarray(decoded), reference.shape)
    if mask is None:
        mask = valid_mask(reference)
    out = np.empty(reference.shape[:2])
    point_distances(reference, decoded, out)  # missing samples give NaN, and are not selected
    return out[mask]


def error_3d(reference: np.ndarray, decoded: np.ndarray, mask: np.ndarray | None = None) -> tuple[float, float]:
    """(3D RMSE, largest 3D error) over the valid samples of ``reference``; (0, 0) without any."""
    d2 = squared_distances(reference, decoded, mask)
    if not d2.size:
        return 0.0, 0.0
    return float(np.sqrt(np.mean(d2))), float(np.sqrt(np.max(d2)))


def rmse_3d(reference: np.ndarray, decoded: np.ndarray, mask: np.ndarray | None = None) -> float:
    """3D RMSE in the unit of the inputs over the valid samples of ``reference``.

    sqrt(mean over valid (frame, marker) samples of the squared Euclidean
    distance). Returns 0.0 when there is no valid sample.
    """
    return error_3d(reference, decoded, mask)[0]


def max_error_3d(reference: np.ndarray, decoded: np.ndarray, mask: np.ndarray | None = None) -> float:
    """Largest Euclidean distance over the valid samples of ``reference``."""
    return error_3d(reference, decoded, mask)[1]

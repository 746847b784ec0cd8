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


#: An isolated spike of the source (a one-frame tracking glitch): a valid sample with valid samples
#: in both neighbouring frames, each of which it is more than SPIKE_RATIO times farther from than
#: they are from each other. The model (smooth trajectories) does not follow it when the error
#: there is at least SPIKE_ERROR_SHARE of the smaller of those two distances (the spike's jump).
#: (The bundled demo sample's Foot_Marker3 at frame 1952: 99 and 92 mm from its neighbours, which
#: are 9.6 mm apart; the error there at 2 mm RMSE is 93.5 mm.)
SPIKE_RATIO = 4.0
SPIKE_ERROR_SHARE = 0.5


@dataclass(frozen=True)
class WorstSample:
    """Where the largest 3D error of a decoded recording is: frame and marker indices, the error (in
    the unit of the points), and whether the source sample there is an isolated spike that the
    decoded one does not follow (SPIKE_RATIO, SPIKE_ERROR_SHARE)."""

    frame: int
    marker: int
    error: float
    spike: bool


def worst_sample(reference: np.ndarray, decoded: np.ndarray, mask: np.ndarray | None = None) -> WorstSample | None:
    """The valid sample of ``reference`` (F, P, 3) farthest from ``decoded`` (the first of equals);
    None without a valid sample."""
    reference = np.asarray(reference)
    if mask is None:
        mask = valid_mask(reference)
    d2 = squared_distances(reference, decoded, mask)  # (the valid samples in C order)
    d2 = np.where(np.isfinite(d2), d2, -1.0)
    if not d2.size or d2.max() < 0:
        return None
    k = int(np.argmax(d2))
    frame, marker = (int(i) for i in np.unravel_index(int(np.flatnonzero(mask)[k]), mask.shape))
    error = math.sqrt(d2[k])
    jump = spike_jump(reference, frame, marker, mask)
    return WorstSample(frame, marker, error, jump > 0 and error >= SPIKE_ERROR_SHARE * jump)


def spike_jump(points: np.ndarray, frame: int, marker: int, mask: np.ndarray | None = None) -> float:
    """The distance from sample (``frame``, ``marker``) of ``points`` to the nearer of its neighbouring
    frames' samples when it is an isolated spike (SPIKE_RATIO), else 0."""
    if not 0 < frame < points.shape[0] - 1:
        return 0.0
    near = np.asarray(points[frame - 1 : frame + 2, marker : marker + 1], dtype=np.float64)
    valid = valid_mask(near) if mask is None else mask[frame - 1 : frame + 2, marker : marker + 1]
    if not valid.all():
        return 0.0
    before, here, after = near[:, 0]
    jump = min(float(np.linalg.norm(here - before)), float(np.linalg.norm(here - after)))
    return jump if jump > SPIKE_RATIO * float(np.linalg.norm(after - before)) else 0.0

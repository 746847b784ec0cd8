"""The two orthonormal bases of the bilinear model: DCT-II in time, PCA in shape.

The DCT basis (paper eq. 10) is never stored: a decoder rebuilds it from the
segment length. ``dct``/``idct`` apply Θᵀ and Θ along the first axis with
scipy's orthonormal DCT-II, which is exactly eq. 10.

scipy is imported where it is first used, not with this module: importing
``scipy.fft`` takes about a third of a second, which commands that transform
nothing (``bstc --help``) need not pay. The transforms call the pocketfft
module behind ``scipy.fft`` directly when it gives scipy.fft's results
(:func:`_pocketfft`), to save scipy.fft's dispatch on each of the many short
transforms of a gappy recording.
"""

from __future__ import annotations

import functools
from collections.abc import Callable

import numpy as np

from .. import threads

#: What a transform costs per sample, in multiply-adds of a matrix product (how
#: :func:`bstcodec.threads.run_parts` weighs work): about 6 ns against 0.05 ns on a 2-core AMD EPYC.
DCT_WORK_PER_SAMPLE = 100
#: Bases of at most this many multiply-adds (D Ks^2) are built in numpy, larger ones by LAPACK, whose
#: import costs more than numpy's loop on a motion-capture basis (docs/speed.md has the timings).
LAPACK_WORK = 1 << 25


def _split_axis(x: np.ndarray, axis: int) -> int | None:
    """The axis along which :func:`_in_parts` splits the transforms of ``x`` along ``axis`` (the last
    other one), or None when they are one part (:func:`bstcodec.threads.parts`)."""
    other = x.ndim - 1 if axis % x.ndim != x.ndim - 1 else x.ndim - 2
    if other < 0 or threads.parts(x.shape[other], x.size * DCT_WORK_PER_SAMPLE) == 1:
        return None
    return other


#: pocketfft's arguments for scipy.fft's ``type=2, norm="ortho"``: the transform types of the
#: DCT-II and its inverse (a DCT-III), and the normalisation (1: divide by sqrt(2 n)).
POCKETFFT_DCT_II, POCKETFFT_DCT_III, POCKETFFT_ORTHO = 2, 3, 1


@functools.cache
def _pocketfft() -> Callable | None:
    """The DCT of the pocketfft that ``scipy.fft`` calls, called directly: scipy.fft's dispatch costs
    about 20 us a call, as much as the transform of a marker's run (a gappy recording has a hundred
    run lengths). None, and scipy.fft is used, when this scipy has no such module or it does not
    give the orthonormal DCT-II and its inverse on a probe.

    The module is loaded from its file when scipy.fft is not imported yet (:func:`_load_pocketfft`):
    scipy.fft's own imports (scipy.special, the array API layer) are most of a fifth of a second,
    which a command line's decode would otherwise wait for (issue 25). It is the module scipy.fft
    calls with the same arguments: the same values, bit for bit.
    """
    try:
        pypocketfft = _load_pocketfft()
        probe = np.cos(np.arange(14.0)).reshape(2, 7)
        n = probe.shape[1]
        k = np.arange(n)
        theta = np.sqrt(2.0 / n) * np.cos(np.pi * (2 * k[None, :] + 1) * k[:, None] / (2 * n))
        theta[0] /= np.sqrt(2.0)  # the orthonormal DCT-II matrix (row u: frequency u)
        forward = pypocketfft.dct(probe, POCKETFFT_DCT_II, (1,), POCKETFFT_ORTHO, None, 1, None)
        inverse = pypocketfft.dct(forward, POCKETFFT_DCT_III, (1,), POCKETFFT_ORTHO, None, 1, None)
        same = np.allclose(forward, probe @ theta.T, rtol=0, atol=1e-12) and np.allclose(
            inverse, probe, rtol=0, atol=1e-12
        )
    except Exception:  # noqa: BLE001 - any failure of a private module: scipy.fft's public functions instead
        return None
    return pypocketfft.dct if same else None


#: The module behind scipy.fft's DCT.
POCKETFFT_MODULE = "scipy.fft._pocketfft.pypocketfft"


def _load_pocketfft():
    """scipy's pocketfft extension module: scipy.fft's own if scipy.fft is imported, else loaded from
    its file (and registered under its name, so that a later ``import scipy.fft`` uses it too)."""
    import sys

    if POCKETFFT_MODULE in sys.modules or "scipy.fft" in sys.modules:
        from scipy.fft._pocketfft import pypocketfft

        return pypocketfft
    import importlib.machinery
    import importlib.util
    from pathlib import Path

    scipy_spec = importlib.util.find_spec("scipy")  # (finds, does not import, the package)
    folder = Path(scipy_spec.submodule_search_locations[0]) / "fft" / "_pocketfft"
    for suffix in importlib.machinery.EXTENSION_SUFFIXES:
        path = folder / f"pypocketfft{suffix}"
        if path.is_file():
            loader = importlib.machinery.ExtensionFileLoader(POCKETFFT_MODULE, str(path))
            spec = importlib.util.spec_from_file_location(POCKETFFT_MODULE, path, loader=loader)
            module = importlib.util.module_from_spec(spec)
            loader.exec_module(module)
            sys.modules[POCKETFFT_MODULE] = module
            return module
    raise ImportError(f"no pypocketfft extension in {folder}")


def _transform(x: np.ndarray, inverse: bool, axis: int, out: np.ndarray | None = None) -> np.ndarray:
    """scipy.fft's orthonormal DCT-II of ``x`` along ``axis``, or its inverse, into ``out`` (which may
    be ``x``) or a new array."""
    fast = _pocketfft() if x.dtype == np.float64 else None
    if fast is not None:
        kind = POCKETFFT_DCT_III if inverse else POCKETFFT_DCT_II
        return fast(x, kind, (axis % x.ndim,), POCKETFFT_ORTHO, out, 1, None)
    import scipy.fft

    fn = scipy.fft.idct if inverse else scipy.fft.dct
    result = fn(x, type=2, norm="ortho", axis=axis, overwrite_x=out is x)
    if out is None or np.shares_memory(result, out):
        return result
    out[...] = result
    return out


def dct(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Apply Θᵀ (orthonormal DCT-II, eq. 10) along ``axis``."""
    return _transform(x, False, axis)


def dct_in_place(x: np.ndarray, axis: int = 0) -> np.ndarray:
    """Apply Θᵀ along ``axis`` of ``x`` (float64), in place."""
    return _in_place(False, x, axis)


def idct(c: np.ndarray, n: int, axis: int = 0) -> np.ndarray:
    """Apply Θ to the first ``c.shape[axis]`` DCT coefficients, giving ``n`` samples."""
    shape = list(c.shape)
    shape[axis] = n
    if c.shape[axis] == 0:
        return np.zeros(shape)
    if c.shape[axis] > n:
        raise ValueError(f"{c.shape[axis]} DCT coefficients for {n} samples")
    if c.shape[axis] < n:  # zero-padded to the length
        padded = np.zeros(shape)
        padded[(slice(None),) * (axis % c.ndim) + (slice(0, c.shape[axis]),)] = c
        c = padded
    other = _split_axis(c, axis)
    if other is None:  # (most calls: the runs of one length of mask-adaptive runs)
        return _transform(c, True, axis)
    return _in_parts(lambda v: _transform(v, True, axis), c, np.empty(shape), other)


def transform_in_place(x: np.ndarray, inverse: bool, axis: int) -> np.ndarray:
    """Apply Θᵀ (or Θ, ``inverse``) along ``axis`` of ``x`` (float64), in place, in one call (for
    work that is already in a thread's part)."""
    return _transform(x, inverse, axis, out=x)


def idct_in_place(c: np.ndarray, axis: int = -1) -> np.ndarray:
    """Apply Θ along ``axis`` of ``c`` (float64, zero-padded to the length), in place."""
    return _in_place(True, c, axis)


def _in_place(inverse: bool, x: np.ndarray, axis: int) -> np.ndarray:
    """The orthonormal DCT-II (or its inverse) along ``axis`` of ``x``, in place, in the parts of
    :func:`_in_parts` when there is work enough to split."""
    other = _split_axis(x, axis)
    if other is None:
        return transform_in_place(x, inverse, axis)
    return _in_parts(lambda v: transform_in_place(v, inverse, axis), x, x, other)


def _in_parts(fn: Callable[[np.ndarray], np.ndarray], x: np.ndarray, out: np.ndarray, other: int) -> np.ndarray:
    """``fn`` (transforms) of ``x`` into ``out``, in the parts of :func:`bstcodec.threads.run_parts`,
    ``x`` split along axis ``other``."""

    def part(a: int, b: int) -> None:
        index = (slice(None),) * other + (slice(a, b),)
        piece = fn(x[index])
        if not np.shares_memory(piece, out):  # (transformed in place already)
            out[index] = piece

    threads.run_parts(part, x.shape[other], x.size * DCT_WORK_PER_SAMPLE)
    return out


def dct_matrix(n: int, k: int | None = None) -> np.ndarray:
    """Return the first ``k`` DCT-II basis vectors of length ``n`` as columns (eq. 10)."""
    k = n if k is None else k
    f = np.arange(n)[:, None]
    u = np.arange(k)[None, :]
    theta = np.sqrt(2.0 / n) * np.cos(np.pi * (2 * f + 1) * u / (2 * n))
    theta[:, 0] = 1.0 / np.sqrt(n)
    return theta


def pca(xc: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Principal axes of the mean-centred rows of ``xc`` (F x D).

    Uses the D x D scatter matrix (eigh), far cheaper than an SVD of F x D.

    Returns
    -------
    energy, basis
        Energies (squared singular values, descending) and the D x D matrix of
        axes as columns, each signed so that its largest entry is positive.
    """
    return pca_of_scatter(xc.T @ xc)


def pca_of_scatter(scatter: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`pca` from the D x D scatter matrix of the centred data."""
    energy, vectors = np.linalg.eigh(scatter)
    order = np.argsort(energy)[::-1]
    energy = np.clip(energy[order], 0.0, None)
    vectors = vectors[:, order]
    flip = vectors[np.argmax(np.abs(vectors), axis=0), np.arange(vectors.shape[1])] < 0
    vectors[:, flip] *= -1.0
    return energy, vectors


def householder_basis(coords: list[np.ndarray], dim: int) -> np.ndarray:
    """Orthonormal D x Ks basis from Householder coordinates.

    Column j is ``Q_j[:, j:] @ (x_j / |x_j|)`` where ``x_j`` has D - j entries and
    Q_j is the product of the reflections of the previous columns (Q_0 = I). The
    result is orthonormal by construction, whatever the (quantised) x_j.

    The D x D product is never formed: with R_j the reflection (acting on rows
    j..D-1) that maps e_j to the unit x_j, the basis is R_0 R_1 ... R_{Ks-1}
    applied to the first Ks columns of the identity, in O(D Ks) memory and
    O(D Ks^2) time: right to left in numpy up to LAPACK_WORK multiply-adds (a
    motion-capture basis, where importing scipy.linalg costs more than the
    loop), else one LAPACK ``dorgqr`` call (the reflections in its
    ``I - tau v v^T`` form), which has no form for a reflection whose first
    entry is 0.
    """
    ks = len(coords)
    if ks == 0:
        return np.eye(dim, 0)
    # Row j of `w` holds x_j / |x_j| - e_1 in its first D - j entries (zeros after).
    w = np.zeros((ks, dim))
    for j, x in enumerate(coords):
        w[j, : len(x)] = x
    w = _unit_rows(w)
    w[:, 0] -= 1.0
    norm = np.einsum("ij,ij->i", w, w)
    head = w[:, 0]
    if dim * ks * ks <= LAPACK_WORK or ((head == 0.0) & (norm > 0.0)).any():  # (LAPACK's v[0] = 1 cannot hold it)
        return _reflect_columns(w, norm, dim)
    import scipy.linalg.lapack

    # LAPACK's H = I - tau v v^T with v = w / w[0] and tau = 2 w[0]^2 / |w|^2 is the same reflection.
    used = norm > 0.0
    v = w / np.where(used, head, 1.0)[:, None]  # rows without a reflection are zero
    # Column j of `a` holds v_j from row j down: row j of the transposed, flat at j * (D + 1).
    shifted = np.zeros((ks, dim + 1))
    shifted[:, :dim] = v
    a = shifted.ravel()[: ks * dim].reshape(ks, dim).T.copy(order="F")
    tau = np.where(used, 2.0 * head**2 / np.where(used, norm, 1.0), 0.0)
    q, _, info = scipy.linalg.lapack.dorgqr(a, tau)
    if info != 0:  # pragma: no cover - dorgqr only fails on bad arguments
        return _reflect_columns(w, norm, dim)
    return q


def _reflect_columns(w: np.ndarray, norm: np.ndarray, dim: int) -> np.ndarray:
    """:func:`householder_basis` by applying the reflections I - 2 w w^T / |w|^2 one by one."""
    ks = len(w)
    out = np.eye(dim, ks)
    for j in range(ks - 1, -1, -1):
        if norm[j] > 0.0:
            wj = w[j, : dim - j]
            tail = out[j:]
            tail -= np.outer(wj * (2.0 / norm[j]), wj @ tail)
    return out


def block_diagonal(blocks: list[np.ndarray]) -> np.ndarray:
    """The matrix holding ``blocks`` one after the other along its diagonal, zero elsewhere."""
    rows, cols = sum(b.shape[0] for b in blocks), sum(b.shape[1] for b in blocks)
    out = np.zeros((rows, cols))
    r = c = 0
    for b in blocks:
        out[r : r + b.shape[0], c : c + b.shape[1]] = b
        r, c = r + b.shape[0], c + b.shape[1]
    return out


def _unit_rows(x: np.ndarray) -> np.ndarray:
    """Each row of ``x`` divided by its length without overflow (e_1 for a zero or non-finite row)."""
    peak = np.abs(x).max(axis=1, initial=0.0)
    bad = ~np.isfinite(peak) | (peak == 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        y = x / peak[:, None]
        y /= np.sqrt(np.einsum("ij,ij->i", y, y))[:, None]
    y[bad] = 0.0
    y[bad, 0] = 1.0
    return y

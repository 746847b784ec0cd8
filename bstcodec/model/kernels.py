"""The model's compiled loops (numba), for the work that does not vectorise.

- :func:`window_hashes` and :func:`copy_stretches`: where one marker copies another at one lag
  (:mod:`bstcodec.model.copies`): the hashed velocity windows that propose candidates, and
  the check of one candidate, in one pass each.
- :func:`householder_coordinates`: the shape basis quantised column after column
  (:func:`bstcodec.model.quantisation.quantise_basis`), each column's reflection applied
  to the columns still to quantise.
- :func:`quantisation_error`: the squared error of quantising magnitudes with one
  step (the step search's inner loop, :func:`bstcodec.model.encoder.coef_error`).
- :func:`component_gains`: what each PCA component's coefficients remove and cost
  (:func:`bstcodec.model.encoder.useful_components`), in one pass.
- :func:`rdo_levels`: the rate–distortion quantiser's levels (:func:`bstcodec.model.quantisation.rdo_levels`).
- :func:`segment_gain_costs`: the coded size of every segment of a segmentation under each of its
  candidate table gains (:func:`bstcodec.model.segmentation.segment_costs`), in one pass.
- :func:`point_distances`: the squared 3D distance of every (frame, marker) sample of two
  recordings, whatever their memory layouts (:func:`bstcodec.motion.squared_distances`).
- :func:`radix_order`: the order that sorts 64-bit keys (the copy search's window hashes), by a
  radix sort.

They are compiled and cached as the entropy coder's (:func:`bstcodec.coding.jit.compiled`,
the one place that decides where numba caches). Importing this module imports numba (a fraction
of a second): the codec imports it only where a kernel runs.
"""

from __future__ import annotations

import numpy as np

from ..coding.entropy import CLASS_FIRST_OCTAVE, CLASSES_PER_OCTAVE, DIRECT_MAX
from ..coding.jit import compiled

#: :func:`radix_order` sorts 64-bit keys by digits of this many bits.
ORDER_RADIX_BITS = 16


@compiled
def _stretch_bounds(d, centre, tolerance2, min_frames, starts, lengths):  # pragma: no cover
    """Runs of at least ``min_frames`` rows of (n, 3) ``d`` within sqrt(``tolerance2``) of ``centre``
    (NaN rows never are); written to ``starts``/``lengths``, their number returned."""
    found = 0
    run = 0
    for i in range(d.shape[0] + 1):
        inside = False
        if i < d.shape[0]:
            e0, e1, e2 = d[i, 0] - centre[0], d[i, 1] - centre[1], d[i, 2] - centre[2]
            inside = e0 * e0 + e1 * e1 + e2 * e2 <= tolerance2
        if inside:
            run += 1
            continue
        if run >= min_frames:
            starts[found] = i - run
            lengths[found] = run
            found += 1
        run = 0
    return found


@compiled
def copy_stretches(d, tolerance2, min_frames, step, max_offset, starts, counts, offsets):  # pragma: no cover
    """The stretches where (n, 3) differences ``d`` (destination - source, NaN where missing) are a constant.

    The constant is first guessed as the median of the finite rows; each run of at least
    ``min_frames`` rows near it gets the offset rint(mean / ``step``) (skipped beyond
    ``max_offset``), and the runs of rows near offset * step inside it are the stretches: written to
    ``starts``, ``counts``, ``offsets`` (rows of 3 integers), their number returned. (Compiled.)
    """
    n = d.shape[0]
    finite = np.empty(n, dtype=np.bool_)
    for i in range(n):
        finite[i] = np.isfinite(d[i, 0] + d[i, 1] + d[i, 2])  # NaN (or an overflow) in any coordinate
    if np.count_nonzero(finite) < min_frames:
        return 0
    guess = np.empty(3)
    for c in range(3):
        guess[c] = np.median(d[finite, c])
    outer_starts = np.empty(n // min_frames + 1, dtype=np.int64)
    outer_lengths = np.empty_like(outer_starts)
    inner_starts = np.empty_like(outer_starts)
    inner_lengths = np.empty_like(outer_starts)
    n_outer = _stretch_bounds(d, guess, tolerance2, min_frames, outer_starts, outer_lengths)
    found = 0
    centre = np.empty(3)
    offset = np.empty(3, dtype=np.int64)
    for r in range(n_outer):
        a, m = outer_starts[r], outer_lengths[r]
        fits = True
        for c in range(3):
            value = np.rint(np.mean(d[a : a + m, c]) / step)
            fits = fits and abs(value) <= max_offset
            offset[c] = np.int64(value) if fits else 0
            centre[c] = value * step
        if not fits:
            continue
        n_inner = _stretch_bounds(d[a : a + m], centre, tolerance2, min_frames, inner_starts, inner_lengths)
        for j in range(n_inner):
            starts[found] = a + inner_starts[j]
            counts[found] = inner_lengths[j]
            offsets[found] = offset
            found += 1
    return found


@compiled
def window_hashes(  # pragma: no cover
    points, weights, grid, max_steps, active_steps, base, sampling, shift, frame, marker, h
):
    """The sampled active windows of :func:`bstcodec.model.copies._window_hashes`; returns their number.

    Velocities (frame differences of (F, P, 3) ``points``) are put on the ``grid``, clipped to
    ``max_steps`` and coded as one integer per frame (x + base y + base^2 z; 0 and "broken" when a
    coordinate is NaN); a window of ``len(weights) - 1`` frames starting at (f, p) is kept when its
    first code's hash bits above ``shift`` are 0 modulo ``sampling``, none of its frames is broken and
    one reaches ``active_steps``; its hash is the wrapping sum of code x weight. Written in (frame,
    marker) order to ``frame``, ``marker``, ``h``. (Compiled: coverage cannot see it.)
    """
    n_frames, n_markers = points.shape[0] - 1, points.shape[1]
    window = weights.size - 1
    code = np.zeros((max(n_frames, 0), n_markers), dtype=np.int64)
    ok = np.zeros((max(n_frames, 0), n_markers), dtype=np.bool_)
    moving = np.zeros((max(n_frames, 0), n_markers), dtype=np.bool_)
    scale = 1.0 / grid
    for f in range(n_frames):
        for p in range(n_markers):
            x = np.rint((points[f + 1, p, 0] - points[f, p, 0]) * scale)
            y = np.rint((points[f + 1, p, 1] - points[f, p, 1]) * scale)
            z = np.rint((points[f + 1, p, 2] - points[f, p, 2]) * scale)
            if np.isnan(x) or np.isnan(y) or np.isnan(z):
                continue
            x = min(max(x, -max_steps), max_steps)
            y = min(max(y, -max_steps), max_steps)
            z = min(max(z, -max_steps), max_steps)
            ok[f, p] = True
            code[f, p] = np.int64(x + base * y + base * base * z)
            moving[f, p] = abs(x) >= active_steps or abs(y) >= active_steps or abs(z) >= active_steps
    found = 0
    for f in range(n_frames - window + 1):
        for p in range(n_markers):
            if ((code[f, p] * weights[0]) >> shift) & (sampling - 1) != 0:
                continue
            unbroken = True
            active = False
            value = np.int64(0)
            for k in range(window):
                unbroken = unbroken and ok[f + k, p]
                active = active or moving[f + k, p]
                value += code[f + k, p] * weights[k + 1]
            if unbroken and active:
                frame[found] = f
                marker[found] = p
                h[found] = value
                found += 1
    return found


@compiled
def householder_coordinates(vectors, steps, max_magnitude, coords):  # pragma: no cover
    """Quantise the orthonormal (D, Ks) ``vectors`` as Householder coordinates; False if a step is too small.

    Column j's coordinates (D - j integers, written one column after the other to ``coords``) are
    sign(x) floor(|x| / steps[j] + 1/2) of x, the unit vector of the column's last D - j entries after
    the reflections of columns 0..j-1 (e_1 if they are 0); all zero, the largest |x| becomes +-1.
    Its reflection maps e_1 to the unit coordinates. (Compiled: coverage cannot see it.)
    """
    dim, ks = vectors.shape
    rest = vectors.copy()  # column j holds vectors[:, j] after reflections 0..j-1
    w = np.empty(dim)
    pos = 0
    for j in range(ks):
        m = dim - j
        norm = 0.0
        for i in range(m):
            norm += rest[j + i, j] * rest[j + i, j]
        norm = np.sqrt(norm)
        q = coords[pos : pos + m]
        any_nonzero = False
        largest = 0
        for i in range(m):
            x = rest[j + i, j] / norm if norm > 0 else (1.0 if i == 0 else 0.0)
            scaled = abs(x) / steps[j] + 0.5
            if not scaled <= max_magnitude:
                return False
            q[i] = np.int64(np.floor(scaled)) * (1 if x > 0 else (-1 if x < 0 else 0))
            any_nonzero = any_nonzero or q[i] != 0
            w[i] = x  # (the unit vector, until the reflection replaces it)
            if abs(x) > abs(w[largest]):
                largest = i
        if not any_nonzero:
            q[largest] = 1 if w[largest] >= 0 else -1
        pos += m
        length = 0.0
        for i in range(m):
            length += float(q[i]) * float(q[i])
        length = np.sqrt(length)
        w_norm = 0.0
        for i in range(m):
            w[i] = q[i] / length - (1.0 if i == 0 else 0.0)
            w_norm += w[i] * w[i]
        if w_norm == 0.0:
            continue
        scale = 2.0 / w_norm
        for c in range(j + 1, ks):
            dot = 0.0
            for i in range(m):
                dot += w[i] * rest[j + i, c]
            for i in range(m):
                rest[j + i, c] -= w[i] * scale * dot
    return True


@compiled
def quantisation_error(magnitudes, step, rounding):  # pragma: no cover
    """Sum of (a - floor(a / step + rounding) step)^2 over the 1-D ``magnitudes`` (Compiled.)"""
    total = 0.0
    for i in range(magnitudes.size):
        a = magnitudes[i]
        e = a - np.floor(a / step + rounding) * step
        total += e * e
    return total


@compiled
def component_gains(full, step, rounding):  # pragma: no cover
    """Per column of (F, K) ``full``: sum of c^2 - (|c| - m step)^2, number of non-zero m and sum of
    log2(m + 1), where m = floor(|c| / step + rounding). (Compiled: coverage cannot see it.)"""
    n, k = full.shape
    energy, error = np.zeros(k), np.zeros(k)
    nonzero, bits = np.zeros(k, dtype=np.int64), np.zeros(k)
    for i in range(n):
        for j in range(k):
            a = abs(full[i, j])
            m = np.floor(a / step + rounding)
            e = a - m * step
            energy[j] += a * a
            error[j] += e * e
            if m > 0:
                nonzero[j] += 1
                bits[j] += np.log2(m + 1.0)
    return energy - error, nonzero, bits


@compiled
def _token(m, negative):  # pragma: no cover
    """The token of the level ``m`` > 0 (``negative``: of -m), as :func:`bstcodec.coding.entropy.tokens_of`."""
    cls = m
    if m > DIRECT_MAX:  # two classes per octave: e = floor(log2 m), then the bit below it
        e = np.int64(np.floor(np.log2(np.float64(m))))
        while (np.int64(1) << (e + 1)) <= m:
            e += 1
        while (np.int64(1) << e) > m:
            e -= 1
        cls = DIRECT_MAX + 1 + CLASSES_PER_OCTAVE * (e - CLASS_FIRST_OCTAVE) + ((m >> (e - 1)) & 1)
    return 2 * cls - 1 + (1 if negative else 0)


@compiled
def rdo_levels(c, step, tables, weight, cost_by_token, levels):  # pragma: no cover
    """The rate–distortion levels of ``c`` (flat) written to ``levels`` (see
    :func:`bstcodec.model.quantisation.rdo_levels`), and their squared error in units of step²
    ((|c| / step - |level|)² summed). (Compiled: coverage cannot see it.)"""
    error = 0.0
    for i in range(c.size):
        x = c[i]
        a = abs(x) / step
        t = tables[i]
        best = 0
        best_cost = a * a + weight * cost_by_token[0, t]
        low = np.int64(np.floor(a))
        for level in (low, low + 1):
            if level == 0:
                continue
            d = a - level
            cost = d * d + weight * cost_by_token[_token(level, x < 0), t]
            if cost < best_cost:
                best, best_cost = level, cost
        levels[i] = -best if x < 0 else best
        d = a - best
        error += d * d
    return error


@compiled
def segment_gain_costs(  # pragma: no cover
    c, starts, row_band, levels, gain_group, n_g, offsets, cost_by_token, step, rounding, max_level
):
    """Bits of the dead-zone levels of ``c`` (F x K, transform layout; segment s is rows starts[s] to
    starts[s + 1]) up to each segment's last non-zero row, per (segment, gain group) key and offset.

    A value of row r (band ``row_band[r]``) in column k has table levels[band, k] + offset, clipped,
    and key s * n_g + gain_group[band]; its token is that of :func:`bstcodec.coding.entropy.tokens_of`
    (magnitudes capped at ``max_level``), its bits ``cost_by_token[token, table]`` (the cost table
    transposed: a value's tables are then neighbours in memory). Returns the (segments x n_g, offsets) bits and each
    segment's Kt. (Compiled: coverage cannot see it.)
    """
    n_seg = starts.size - 1
    n_tables = cost_by_token.shape[1]
    ks = c.shape[1]
    out = np.zeros((n_seg * n_g, offsets.size))
    # Zeros (most values) are counted per (key, level) and costed once per pair at the end; a level
    # beyond the offsets' reach of the tables' ends costs as the end does.
    reach = max(abs(offsets[0]), abs(offsets[-1]))
    zeros = np.zeros((n_seg * n_g, n_tables + 2 * reach), dtype=np.int64)
    kt = np.zeros(n_seg, dtype=np.int64)
    for s in range(n_seg):
        last = -1
        for r in range(starts[s + 1] - 1, starts[s] - 1, -1):
            for k in range(ks):
                if abs(c[r, k]) / step + rounding >= 1.0:
                    last = r
                    break
            if last >= 0:
                break
        kt[s] = last - starts[s] + 1 if last >= 0 else 0
        for r in range(starts[s], last + 1):
            band = row_band[r]
            key = s * n_g + gain_group[band]
            row = out[key]
            for k in range(ks):
                x = c[r, k]
                m = np.int64(np.floor(min(abs(x) / step + rounding, max_level)))
                if m == 0:
                    zeros[key, min(max(levels[band, k], -reach), n_tables - 1 + reach) + reach] += 1
                    continue
                tok = _token(m, x < 0)
                level = levels[band, k]
                bits = cost_by_token[tok]
                for j in range(offsets.size):
                    row[j] += bits[min(max(level + offsets[j], 0), n_tables - 1)]
    zero_bits = cost_by_token[0]
    for key in range(n_seg * n_g):
        for i in range(zeros.shape[1]):
            if zeros[key, i]:
                for j in range(offsets.size):
                    out[key, j] += zeros[key, i] * zero_bits[min(max(i - reach + offsets[j], 0), n_tables - 1)]
    return out, kt


@compiled
def point_distances(reference, decoded, out):  # pragma: no cover
    """``out[f, p]`` = (dx² + dy²) + dz² of ``decoded[f, p] - reference[f, p]`` (F, P, 3), the sums in
    numpy's order; one pass, where numpy's elementwise operations on arrays of different layouts
    (a C3D reader's frames-contiguous points, a decoder's markers-contiguous ones) stride badly.
    (Compiled: coverage cannot see it.)
    """
    for f in range(reference.shape[0]):
        for p in range(reference.shape[1]):
            dx = np.float64(decoded[f, p, 0]) - np.float64(reference[f, p, 0])
            dy = np.float64(decoded[f, p, 1]) - np.float64(reference[f, p, 1])
            dz = np.float64(decoded[f, p, 2]) - np.float64(reference[f, p, 2])
            out[f, p] = (dx * dx + dy * dy) + dz * dz


@compiled
def radix_order(keys):  # pragma: no cover
    """The stable order that sorts the unsigned 64-bit ``keys``: ``np.argsort(keys, kind="stable")`` by a
    least-significant-digit radix sort (ORDER_RADIX_BITS per pass). (Compiled: coverage cannot see it.)
    """
    n = keys.size
    order = np.arange(n)
    spare = np.empty(n, dtype=np.int64)
    digits = 1 << ORDER_RADIX_BITS
    mask = np.uint64(digits - 1)
    for shift in range(0, 64, ORDER_RADIX_BITS):
        start = np.zeros(digits + 1, dtype=np.int64)
        for i in range(n):
            start[np.int64((keys[i] >> np.uint64(shift)) & mask) + 1] += 1
        for d in range(digits):
            start[d + 1] += start[d]
        for i in range(n):  # stable: equal digits keep the previous passes' order
            j = order[i]
            d = np.int64((keys[j] >> np.uint64(shift)) & mask)
            spare[start[d]] = j
            start[d] += 1
        order, spare = spare, order
    return order

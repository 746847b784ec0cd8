"""What two interleaved rANS states would save a decode: the zero flags of a real file, timed both ways.

    python tools/rans_interleave.py                        # the speed recording
    python tools/rans_interleave.py path/to/file.c3d --rounds 50

A ``.bst`` segment's coefficients are read from one rANS stream (spec §3.3-§3.5):
per table, a zero flag for every coefficient, then the non-zero ones' tokens. Each
symbol's state depends on the one before, so the decoder's loop is one chain of
dependent multiplications. A format with two states taking the symbols in turn
(``ryg_rans``'s interleaving) would give the processor two independent chains.

This tool measures what that would buy on the zero flags, most of a long segment's
symbols: it takes the file's first segment's flags in the format's decoding order
(by table, then band, row and column) with their tables' zero probabilities, codes
them with one state and with two, decodes both with loops written as the codec's
(:func:`bstcodec.coding.kernels.decode_bands`' flag step: the state update, the position of
every non-zero kept, the refill), checks that both give the flags back, and prints
their median times beside the whole file's decode. The tokens' loop would gain
about as much per symbol; the flags are the bulk. Only the format could make this
change (the spec's stream, every file's bytes): this measures whether it is worth
it. Machines are noisy: this is a tool, not a test of speed.
"""

from __future__ import annotations

import statistics
import sys
import time
from pathlib import Path

import numba
import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bstcodec.coding.kernels import PRECISION_BITS, WORD_BITS  # noqa: E402
from tools.thread_trace import file_bytes, input_parser  # noqa: E402

#: The states a decoder of the interleaved stream keeps.
INTERLEAVED = 2
#: Untimed calls first: compiled, caches warm.
WARMUP = 3
#: The stream's constants (spec §3.3), as the compiled loops take them (numba freezes globals).
_MASK = np.uint64((1 << PRECISION_BITS) - 1)
_ONE = np.uint64(1 << PRECISION_BITS)
_SHIFT = np.uint64(PRECISION_BITS)
_LOW = np.uint64(1 << WORD_BITS)
_WORD_SHIFT = np.uint64(WORD_BITS)


@numba.njit(cache=False)
def encode_flags(nonzero, zero_freq, n_states):  # pragma: no cover - compiled
    """Words and final states of the flags coded by ``n_states`` states in turn (flag j by state
    j % n_states), pushed in reverse decoding order as the codec's encoder does (§3.3)."""
    words = np.empty(nonzero.size + 2, dtype=np.uint32)
    n_words = 0
    states = np.full(n_states, _LOW, dtype=np.uint64)
    for j in range(nonzero.size - 1, -1, -1):
        s = j % n_states
        f0 = np.uint64(zero_freq[j])
        freq = _ONE - f0 if nonzero[j] else f0
        start = f0 if nonzero[j] else np.uint64(0)
        x = states[s]
        if x >= ((_LOW >> _SHIFT) << _WORD_SHIFT) * freq:
            words[n_words] = np.uint32(x & np.uint64(0xFFFFFFFF))
            n_words += 1
            x >>= _WORD_SHIFT
        states[s] = ((x // freq) << _SHIFT) + (x % freq) + start
    return words[:n_words].copy(), states


@numba.njit(cache=False)
def decode_one(words, states, zero_freq, positions, where):  # pragma: no cover - compiled
    """The flags of one state (the codec's loop); returns how many are non-zero, their positions in ``where``."""
    head = states[0]
    stack = words.size
    found = 0
    for j in range(zero_freq.size):
        f0 = np.uint64(zero_freq[j])
        x = head & _MASK
        nonzero = x >= f0
        head = (head >> _SHIFT) * ((_ONE - f0) if nonzero else f0) + (x - (f0 if nonzero else np.uint64(0)))
        where[found] = positions[j]
        found += nonzero
        if head < _LOW and stack > 0:
            stack -= 1
            head = (head << _WORD_SHIFT) | np.uint64(words[stack])
    return found


@numba.njit(cache=False)
def decode_two(words, states, zero_freq, positions, where):  # pragma: no cover - compiled
    """The flags (an even number) of two states taking them in turn: two independent chains in one loop."""
    a, b = states[0], states[1]
    stack = words.size
    found = 0
    for j in range(0, zero_freq.size - 1, 2):
        f0 = np.uint64(zero_freq[j])
        g0 = np.uint64(zero_freq[j + 1])
        x = a & _MASK
        y = b & _MASK
        nz_a = x >= f0
        nz_b = y >= g0
        a = (a >> _SHIFT) * ((_ONE - f0) if nz_a else f0) + (x - (f0 if nz_a else np.uint64(0)))
        b = (b >> _SHIFT) * ((_ONE - g0) if nz_b else g0) + (y - (g0 if nz_b else np.uint64(0)))
        where[found] = positions[j]
        found += nz_a
        where[found] = positions[j + 1]
        found += nz_b
        if a < _LOW and stack > 0:
            stack -= 1
            a = (a << _WORD_SHIFT) | np.uint64(words[stack])
        if b < _LOW and stack > 0:
            stack -= 1
            b = (b << _WORD_SHIFT) | np.uint64(words[stack])
    return found


def flags_of(data: bytes) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(non-zero, zero frequency, flat position) of the first segment's coefficients, in decoding order
    (an even number of them: the last is left out when they are odd, for :func:`decode_two`)."""
    from bstcodec.coding import entropy, tablemodel
    from bstcodec.format import bitstream

    coded = bitstream.read(data).coded
    if coded.flags & bitstream.FLAG_RUNS:
        raise SystemExit("a file of mask-adaptive runs: its coefficients are not in bands (pick another)")
    segment = coded.segments[0]
    q = segment.q
    tables = tablemodel.coef_tables(coded.tables, segment.gains, q.shape[0], segment.length)
    rows, cols = np.indices(q.shape)
    order = np.lexsort((cols.ravel(), rows.ravel(), tables.ravel()))  # by table, then row, then column
    zero_freq = entropy.zero_frequencies()[tables.ravel()[order], 0]
    order = order[: len(order) - len(order) % INTERLEAVED]
    return (q.ravel()[order] != 0), zero_freq[: len(order)].astype(np.uint32), order.astype(np.int32)


def median_ms(fn, rounds: int) -> float:
    """Median time of ``fn()`` in ms, after WARMUP untimed calls."""
    for _ in range(WARMUP):
        fn()
    times = []
    for _ in range(rounds):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return statistics.median(times) * 1e3


def main(argv: list[str] | None = None) -> int:
    args = input_parser(__doc__, rounds=50).parse_args(argv)
    import bstcodec

    name, data = file_bytes(args.input)
    nonzero, zero_freq, positions = flags_of(data)
    expected = positions[nonzero]
    where = np.empty(len(positions) + 1, dtype=np.int32)
    times = {}
    for label, n_states, decode in (("one state", 1, decode_one), ("two states", INTERLEAVED, decode_two)):
        words, states = encode_flags(nonzero, zero_freq, n_states)
        found = decode(words, states, zero_freq, positions, where)
        if found != len(expected) or not np.array_equal(where[:found], expected):
            raise SystemExit(f"{label}: the decoded flags differ from the coded ones")
        times[label] = median_ms(lambda d=decode, w=words, s=states: d(w, s, zero_freq, positions, where), args.rounds)
    whole = median_ms(lambda: bstcodec.decode(data), args.rounds)
    one, two = times["one state"], times["two states"]
    print(f"{name}: {len(positions)} zero flags ({int(nonzero.sum())} non-zero), decoded and checked both ways")
    print(f"one state {one:.3f} ms, two interleaved states {two:.3f} ms ({two / one:.2f} of the time)")
    print(f"the file's whole decode {whole:.2f} ms: interleaving would save about {(one - two) / whole:.1%} of it")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

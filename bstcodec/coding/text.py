"""A context model of short byte strings (the labels), coded with the rANS stream of spec §3.3.

LZMA2 and zstd find repeats; a few hundred bytes of labels (``LeftThigh``, ``RightThigh``, ...)
hold few long ones but many short, predictable contexts. The model (spec §3.6) is PPM: each byte is
predicted by the bytes seen after its last ORDER bytes, escaping to shorter contexts (method C:
an escape weighs as many as the bytes the context has seen, and the bytes a longer context offered
are excluded) down to a uniform choice among the bytes no context offered. Counts are learnt from
nothing as the bytes go, the same way by encoder and decoder, and a context's counts are halved
when they pass MAX_CONTEXT_COUNT. Each choice is one rANS symbol of 24-bit frequencies.

Encoding is plain Python (the strings it takes are at most MAX_BYTES long). Decoding runs the
compiled kernel (:func:`bstcodec.coding.kernels.text_decode`, many times faster) once the kernels
are loaded, and the same model in plain Python before that (a short command such as ``bstc info``
does not load numba for a list of labels).
"""

from __future__ import annotations

import sys

import numpy as np

from .interpreted import PRECISION_BITS, WORD_BITS, stream_of_words, words_of_stream

#: The longest context, in bytes.
ORDER = 3
#: The longest string the model codes (it is plain Python, byte by byte).
MAX_BYTES = 1 << 12
#: A context whose counts sum past this has them halved (rounding up), so that frequencies stay
#: far above 1 in 2**PRECISION_BITS.
MAX_CONTEXT_COUNT = 1 << 13
BYTE_VALUES = 256

_ONE = 1 << PRECISION_BITS
_MASK = _ONE - 1
_WORD_MASK = (1 << WORD_BITS) - 1
_LOW = 1 << WORD_BITS


class _Model:
    """The counts of every context of orders 0 to ORDER (a context is its bytes: its order is its length)."""

    def __init__(self) -> None:
        self.counts: dict[bytes, dict[int, int]] = {}
        self.totals: dict[bytes, int] = {}

    def contexts(self, history: bytes) -> list[tuple[list[tuple[int, int]], int]]:
        """Per context of ``history``'s last bytes that has counts, longest first: its (byte, count)
        pairs in byte order and their sum."""
        out = []
        for k in range(min(ORDER, len(history)), -1, -1):
            context = history[len(history) - k :]
            seen = self.counts.get(context)
            if seen:
                out.append((sorted(seen.items()), self.totals[context]))
        return out

    def update(self, history: bytes, byte: int) -> None:
        for k in range(min(ORDER, len(history)) + 1):
            context = history[len(history) - k :]
            seen = self.counts.setdefault(context, {})
            seen[byte] = seen.get(byte, 0) + 1
            total = self.totals.get(context, 0) + 1
            if total > MAX_CONTEXT_COUNT:
                for b in seen:
                    seen[b] = (seen[b] + 1) // 2
                total = sum(seen.values())
            self.totals[context] = total


def _offered(pairs: list[tuple[int, int]], total: int, excluded: set[int]) -> tuple[list[tuple[int, int]], int]:
    """The pairs not excluded and T, their counts' sum plus their number (§3.6 step 1)."""
    if excluded:
        pairs = [p for p in pairs if p[0] not in excluded]
        total = sum(c for _, c in pairs)
    return pairs, total + len(pairs)


def _uniform(excluded: set[int]) -> tuple[list[int], int]:
    """The byte values no context offered, in order, and each one's frequency (the last gets the rest)."""
    rest = [b for b in range(BYTE_VALUES) if b not in excluded] if excluded else list(range(BYTE_VALUES))
    return rest, _ONE // len(rest)


def encode(data: bytes) -> bytes:
    """The rANS stream (§3.3, its words' bytes as :func:`stream_of_words` stores them) of ``data`` (at
    most MAX_BYTES) under the model."""
    if len(data) > MAX_BYTES:
        raise ValueError(f"the text model codes at most {MAX_BYTES} bytes")
    model, symbols = _Model(), []
    for i, byte in enumerate(data):
        history = data[max(0, i - ORDER) : i]
        excluded: set[int] = set()
        for pairs, total in model.contexts(history):
            pairs, t = _offered(pairs, total, excluded)
            if not pairs:
                continue
            cum = 0
            for b, c in pairs:
                f = (c << PRECISION_BITS) // t
                if b == byte:
                    symbols.append((cum, f))
                    break
                cum += f
            else:
                symbols.append((cum, _ONE - cum))  # the escape
                excluded.update(b for b, _ in pairs)
                continue
            break
        else:
            rest, share = _uniform(excluded)
            j = rest.index(byte)
            symbols.append((j * share, share if j < len(rest) - 1 else _ONE - j * share))
        model.update(history, byte)
    head, stack = 0, []
    for cum, freq in reversed(symbols):  # (a stack: pushed last to first)
        if (head >> (2 * WORD_BITS - PRECISION_BITS)) >= freq:
            stack.append(head & _WORD_MASK)
            head >>= WORD_BITS
        head = (head // freq) * _ONE + cum + head % freq
    words = [*stack, head & _WORD_MASK, head >> WORD_BITS]
    while words and words[-1] == 0:
        words.pop()
    return stream_of_words(np.array(words, dtype=np.uint64))


#: The compiled kernels' module: once it is imported, decoding uses it.
_COMPILED = f"{__package__}.kernels"


def decode(stream: bytes, size: int, compiled: bool | None = None) -> bytes | None:
    """The ``size`` bytes (at most MAX_BYTES) coded in ``stream`` (:func:`encode`), or None when it does
    not hold exactly them or ends in a zero byte (a symbol beyond the frequencies cannot occur: they
    sum to 2**PRECISION_BITS). ``compiled``: the kernel (True) or plain Python (False); by default the
    kernel once loaded."""
    if size > MAX_BYTES or (stream and stream[-1] == 0):
        return None
    if compiled if compiled is not None else _COMPILED in sys.modules:
        from .kernels import text_decode

        out = np.zeros(size, dtype=np.uint8)
        words = np.ascontiguousarray(words_of_stream(stream), dtype=np.uint32)
        return out.tobytes() if text_decode(words, size, ORDER, MAX_CONTEXT_COUNT, out) else None
    words = [int(w) for w in words_of_stream(stream)]
    if len(words) >= 2:
        head, stack = (words[-1] << WORD_BITS) | words[-2], words[:-2]
    else:
        head, stack = (words[0] if words else 0), []
    model, out = _Model(), bytearray()
    for i in range(size):
        history = bytes(out[max(0, i - ORDER) : i])
        excluded: set[int] = set()
        byte = -1
        for pairs, total in model.contexts(history):
            pairs, t = _offered(pairs, total, excluded)
            if not pairs:
                continue
            x, cum = head & _MASK, 0
            for b, c in pairs:
                f = (c << PRECISION_BITS) // t
                if x < cum + f:
                    byte = b
                    break
                cum += f
            else:
                f = _ONE - cum  # the escape
                excluded.update(b for b, _ in pairs)
            head = (head >> PRECISION_BITS) * f + (x - cum)
            if head < _LOW and stack:
                head = (head << WORD_BITS) | stack.pop()
            if byte >= 0:
                break
        if byte < 0:
            rest, share = _uniform(excluded)
            x = head & _MASK
            j = min(x // share, len(rest) - 1)
            cum = j * share
            f = share if j < len(rest) - 1 else _ONE - cum
            byte = rest[j]
            head = (head >> PRECISION_BITS) * f + (x - cum)
            if head < _LOW and stack:
                head = (head << WORD_BITS) | stack.pop()
        out.append(byte)
        model.update(history, byte)
    return bytes(out) if head == 0 and not stack else None

"""``LABL``: the marker labels (``spec/bst-format.md`` §5).

From 6.0 the list is a packed string (§18) of either the labels as ``text`` values or their
*front codes*: each label as the bytes it shares with the previous one plus its own suffix, or as
"the previous label with its trailing number plus one" (``Marker_1``, ``Marker_2``, ...). Labels of
one subject share a prefix (``Derrick:C7``, ``Derrick:CLAV``), numbered markers count up: the
payload of a recording's 41 labels takes 138 bytes instead of 168 (``kinematics_racing_static``),
of 54 ``Marker_n`` labels 29 instead of 93 (``optotrak``). Before 6.0: one zstd frame of the text list.
"""

from __future__ import annotations

import functools
import os

from ..errors import FormatError
from .binary import ByteReader, ByteWriter, decompress_exact, pack, unpack
from .container import Chunk
from .values import MAX_LABEL_BYTES

#: The first major whose LABL is a coding byte and a packed string.
PACKED_LABELS_MAJOR = 6
#: Codings of the label list: ``text`` values, front codes, or (from 7.0) front codes split into their
#: codes and their suffixes, each suffix ended by SUFFIX_END (a text compressor then sees text).
CODING_TEXT, CODING_FRONT, CODING_SPLIT = 0, 1, 2
#: The first major with CODING_SPLIT.
SPLIT_LABELS_MAJOR = 7
SUFFIX_END = b"\n"
#: The front code of "the previous label, its trailing decimal number plus one".
NEXT_NUMBER = 0
#: Bytes of a front-coded or text label beyond its own (a varint code and a varint length), and of a
#: text label before 6.0 (its varint length).
LABEL_OVERHEAD, OLD_LABEL_OVERHEAD = 8, 2
_DIGITS = b"0123456789"
#: Label lists whose LABL payload :func:`payload` remembers.
PAYLOADS_KEPT = 4


def payload(labels: list[str], text: bool = True) -> bytes:
    """LABL of ``labels``: the smallest of the codings (the split one when no suffix holds SUFFIX_END),
    each packed by the smallest method (``text``: the text model among them, from 8.0).

    Remembered for the last few label lists: an encode writes its candidates' files to measure them,
    each with the same labels, and packing them tries several coders (the text model in plain Python)."""
    return _payload(tuple(labels), text)


@functools.lru_cache(maxsize=PAYLOADS_KEPT)
def _payload(labels: tuple[str, ...], text: bool) -> bytes:
    encoded = [label.encode("utf-8") for label in labels]
    codings = [(CODING_TEXT, _text_list(encoded)), (CODING_FRONT, front_codes(encoded))]
    split = split_front_codes(encoded)
    if split is not None:
        codings.append((CODING_SPLIT, split))
    candidates = []
    for coding, blob in codings:
        w = ByteWriter()
        w.u8(coding)
        pack(w, blob, tuned=True, text=text)
        candidates.append(w.getvalue())
    return min(candidates, key=len)


def read(chunk: Chunk, n_markers: int, major: int) -> list[str]:
    """The ``n_markers`` labels of a LABL chunk of a file of format ``major``."""
    r = chunk.reader()
    limit = n_markers * (MAX_LABEL_BYTES + LABEL_OVERHEAD)
    if major < PACKED_LABELS_MAJOR:
        size = r.varint("labels size", n_markers * (MAX_LABEL_BYTES + OLD_LABEL_OVERHEAD))
        blob = decompress_exact(bytes(r.rest()), size, "labels", offset=chunk.offset, chunk=chunk.type)
        coding = CODING_TEXT
    else:
        coding = r.u8("label coding")
        if coding not in (CODING_TEXT, CODING_FRONT) and not (coding == CODING_SPLIT and major >= SPLIT_LABELS_MAJOR):
            raise r.error(f"unknown label coding {coding}")
        blob = unpack(r, limit, "labels")
        r.expect_end("LABL chunk")
    lr = ByteReader(blob, chunk.offset, chunk.type)
    if coding == CODING_TEXT:
        labels = [lr.text("label", MAX_LABEL_BYTES) for _ in range(n_markers)]
    elif coding == CODING_FRONT:
        labels = _read_front_codes(lr, n_markers)
    else:
        labels = _read_split_front_codes(lr, n_markers)
    lr.expect_end("labels")
    return labels


def _text_list(encoded: list[bytes]) -> bytes:
    w = ByteWriter()
    for label in encoded:
        w.varint(len(label))
        w.raw(label)
    return w.getvalue()


def next_number(previous: bytes) -> bytes | None:
    """``previous`` with its trailing decimal number plus one, as wide as it was at least
    (``b"M09"`` -> ``b"M10"``, ``b"M9"`` -> ``b"M10"``); None without a trailing digit."""
    digits = len(previous) - len(previous.rstrip(_DIGITS))
    if not digits:
        return None
    number = previous[-digits:]
    return previous[:-digits] + str(int(number) + 1).zfill(digits).encode("ascii")


def _front_code_parts(encoded: list[bytes]) -> list[tuple[int, bytes | None]]:
    """Each label's front code and its suffix (None for the next number of the previous label)."""
    parts: list[tuple[int, bytes | None]] = []
    previous = b""
    for label in encoded:
        if label == next_number(previous):
            parts.append((NEXT_NUMBER, None))
        else:
            shared = len(os.path.commonprefix([label, previous]))
            parts.append((shared + 1, label[shared:]))
        previous = label
    return parts


def front_codes(encoded: list[bytes]) -> bytes:
    """Coding 1's bytes: each label's front code, then (unless it is the next number) its suffix's
    length and bytes."""
    w = ByteWriter()
    for code, suffix in _front_code_parts(encoded):
        w.varint(code)
        if suffix is not None:
            w.varint(len(suffix))
            w.raw(suffix)
    return w.getvalue()


def split_front_codes(encoded: list[bytes]) -> bytes | None:
    """The front codes' varint codes, then the suffixes each ended by SUFFIX_END; None when a suffix holds it."""
    parts = _front_code_parts(encoded)
    suffixes = [suffix for _, suffix in parts if suffix is not None]
    if any(SUFFIX_END in suffix for suffix in suffixes):
        return None
    codes = ByteWriter()
    for code, _ in parts:
        codes.varint(code)
    return codes.getvalue() + b"".join(suffix + SUFFIX_END for suffix in suffixes)


def _read_front_codes(r: ByteReader, n_markers: int) -> list[str]:
    def suffix(shared: int) -> bytes:
        return bytes(r.take(r.varint("label suffix length", MAX_LABEL_BYTES - shared), "label suffix"))

    return _front_coded(r, n_markers, lambda: r.varint("label code", MAX_LABEL_BYTES + 1), suffix)


def _read_split_front_codes(r: ByteReader, n_markers: int) -> list[str]:
    codes = iter([r.varint("label code", MAX_LABEL_BYTES + 1) for _ in range(n_markers)])
    suffixes = iter(bytes(r.rest()).split(SUFFIX_END))

    def suffix(shared: int) -> bytes:
        found = next(suffixes, None)
        if found is None:
            raise r.error("fewer label suffixes than labels that have one")
        return found

    labels = _front_coded(r, n_markers, lambda: next(codes), suffix)
    if next(suffixes, None) != b"" or next(suffixes, None) is not None:
        raise r.error("the label suffixes do not end with the last label's")
    return labels


def _front_coded(r: ByteReader, n_markers: int, next_code, next_suffix) -> list[str]:
    """``n_markers`` labels from their front codes: ``next_code()`` gives each code and
    ``next_suffix(shared)`` a suffix after ``shared`` bytes of the previous label."""
    labels = []
    previous = b""
    for _ in range(n_markers):
        code = next_code()
        if code == NEXT_NUMBER:
            label = next_number(previous) if len(previous) < MAX_LABEL_BYTES else None
            if label is None:
                raise r.error("a label coded as the next number follows one without a trailing number")
        else:
            shared = code - 1
            if shared > len(previous):
                raise r.error(f"a label shares {shared} bytes with a previous label of {len(previous)}")
            label = previous[:shared] + next_suffix(shared)
        if len(label) > MAX_LABEL_BYTES:
            raise r.error(f"a label of more than {MAX_LABEL_BYTES} bytes")
        try:
            labels.append(label.decode("utf-8"))
        except UnicodeDecodeError as exc:
            raise FormatError("a label is not valid UTF-8", offset=r.offset, chunk=r.chunk) from exc
        previous = label
    return labels

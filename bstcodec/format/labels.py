"""``LABL``: the marker labels (``spec/bst-format.md`` §5).

From 6.0 the list is a packed string (§18) of either the labels as ``text`` values or their
*front codes*: each label as the bytes it shares with the previous one plus its own suffix, or as
"the previous label with its trailing number plus one" (``Marker_1``, ``Marker_2``, ...). Labels of
one subject share a prefix (``Derrick:C7``, ``Derrick:CLAV``), numbered markers count up: the
payload of a recording's 41 labels takes 138 bytes instead of 168 (``kinematics_racing_static``),
of 54 ``Marker_n`` labels 29 instead of 93 (``optotrak``). Before 6.0: one zstd frame of the text list.
"""

from __future__ import annotations

import os

from ..errors import FormatError
from .binary import ByteReader, ByteWriter, decompress_exact, pack, unpack
from .container import Chunk
from .values import MAX_LABEL_BYTES

#: The first major whose LABL is a coding byte and a packed string.
PACKED_LABELS_MAJOR = 6
#: Codings of the label list: ``text`` values, or front codes.
CODING_TEXT, CODING_FRONT = 0, 1
#: The front code of "the previous label, its trailing decimal number plus one".
NEXT_NUMBER = 0
#: Bytes of a front-coded or text label beyond its own (a varint code and a varint length), and of a
#: text label before 6.0 (its varint length).
LABEL_OVERHEAD, OLD_LABEL_OVERHEAD = 8, 2
_DIGITS = b"0123456789"


def payload(labels: list[str]) -> bytes:
    """LABL of ``labels``: the smaller of the two codings."""
    encoded = [label.encode("utf-8") for label in labels]
    candidates = []
    for coding, blob in ((CODING_TEXT, _text_list(encoded)), (CODING_FRONT, _front_codes(encoded))):
        w = ByteWriter()
        w.u8(coding)
        pack(w, blob, tuned=True)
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
        if coding not in (CODING_TEXT, CODING_FRONT):
            raise r.error(f"unknown label coding {coding}")
        blob = unpack(r, limit, "labels")
        r.expect_end("LABL chunk")
    lr = ByteReader(blob, chunk.offset, chunk.type)
    if coding == CODING_TEXT:
        labels = [lr.text("label", MAX_LABEL_BYTES) for _ in range(n_markers)]
    else:
        labels = _read_front_codes(lr, n_markers)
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


def _front_codes(encoded: list[bytes]) -> bytes:
    w = ByteWriter()
    previous = b""
    for label in encoded:
        if label == next_number(previous):
            w.varint(NEXT_NUMBER)
        else:
            shared = len(os.path.commonprefix([label, previous]))
            w.varint(shared + 1)
            w.varint(len(label) - shared)
            w.raw(label[shared:])
        previous = label
    return w.getvalue()


def _read_front_codes(r: ByteReader, n_markers: int) -> list[str]:
    labels = []
    previous = b""
    for _ in range(n_markers):
        code = r.varint("label code", MAX_LABEL_BYTES + 1)
        if code == NEXT_NUMBER:
            label = next_number(previous) if len(previous) < MAX_LABEL_BYTES else None
            if label is None:
                raise r.error("a label coded as the next number follows one without a trailing number")
        else:
            shared = code - 1
            if shared > len(previous):
                raise r.error(f"a label shares {shared} bytes with a previous label of {len(previous)}")
            n = r.varint("label suffix length", MAX_LABEL_BYTES - shared)
            label = previous[:shared] + bytes(r.take(n, "label suffix"))
        if len(label) > MAX_LABEL_BYTES:
            raise r.error(f"a label of more than {MAX_LABEL_BYTES} bytes")
        try:
            labels.append(label.decode("utf-8"))
        except UnicodeDecodeError as exc:
            raise FormatError("a label is not valid UTF-8", offset=r.offset, chunk=r.chunk) from exc
        previous = label
    return labels

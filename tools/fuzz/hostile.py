"""Hand-built hostile ``.bst`` files: CRC-valid, tiny, and declaring absurd things.

Each function returns the bytes of a file that the fuzz harness or code review
found to break a property of ``bstcodec.decode``; ``tests/fuzz_regressions/``
holds their output (``python tools/fuzz/hostile.py --write`` rewrites them).
The files go through the real writer (:func:`bstcodec.format.bitstream.write`), so
every chunk, symbol block and CRC is well-formed: only the values are hostile.
"""

from __future__ import annotations

import argparse
import struct
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import zstandard

ROOT = Path(__file__).resolve().parents[2]
sys.path.append(str(ROOT))  # after PYTHONPATH: a bstcodec given there wins

from bstcodec import extras  # noqa: E402
from bstcodec.coding import channels  # noqa: E402
from bstcodec.coding.tablemodel import N_BANDS, P_START, TableModel  # noqa: E402
from bstcodec.format import bitstream, container, values  # noqa: E402
from bstcodec.format.binary import ByteWriter  # noqa: E402
from bstcodec.format.values import Coded, Header, Segment, Shape  # noqa: E402
from bstcodec.model import copies  # noqa: E402

REGRESSIONS = ROOT / "tests" / "fuzz_regressions"
VECTORS = ROOT / "spec" / "vectors"
#: zstd frame header: magic, then the frame header descriptor byte.
ZSTD_MAGIC = b"\x28\xb5\x2f\xfd"
#: Descriptor: single segment, 8-byte frame content size field.
ZSTD_SINGLE_SEGMENT_FCS8 = 0xE0
#: Frame content size declared by the hostile labels frame (1 TiB).
HUGE_CONTENT_SIZE = 1 << 40


def coded(n_frames: int, n_markers: int, n_modelled: int, ks: int, shape: Shape, n_p: int = 1) -> Coded:
    """A minimal consistent :class:`Coded`: every modelled sample valid, one segment, no coefficient."""
    return Coded(
        header=Header(n_frames, n_markers, 100.0),
        labels=[""] * n_markers,
        modelled=np.arange(n_modelled),
        mask=np.ones((n_frames, n_modelled), dtype=bool),
        coef_step=1.0,
        ks=ks,
        shape=shape,
        tables=TableModel(n_p, 1, np.full((ks, n_p), P_START), np.zeros(N_BANDS, dtype=np.int64)),
        segments=[Segment(n_frames, np.zeros(1, dtype=np.int64), np.zeros((0, ks), dtype=np.int64))],
    )


def identity_many_markers(n_markers: int = 65535) -> bytes:
    """One frame of 65535 modelled markers, identity shape basis: D = 196605, Ks = D.

    The decoder builds the D x D identity (``np.eye``, 288 GiB) to multiply by it.
    """
    dim = 3 * n_markers
    return bitstream.write(coded(1, n_markers, n_markers, dim, Shape(0, 1.0, np.zeros(dim, dtype=np.int64))))


def stored_basis_large(n_markers: int = 600, ks: int = 1200) -> bytes:
    """One frame, a stored Householder basis of D = 1800 and Ks = 1200 all-zero coordinates (217 bytes).

    Building the basis costs O(D^2 Ks) = 4e9 multiply-adds, seconds of CPU.
    """
    dim = 3 * n_markers
    basis = [np.zeros(dim - k, dtype=np.int64) for k in range(ks)]
    shape = Shape(1, 1.0, np.zeros(dim, dtype=np.int64), 1.0, np.zeros(ks, dtype=np.int64), basis)
    return bitstream.write(coded(1, n_markers, n_markers, ks, shape))


def many_component_levels(n_markers: int = 65535) -> bytes:
    """Ks = D = 196605 and NP = 29: MODL holds 5.7 million component-level deltas in a few bytes."""
    dim = 3 * n_markers
    return bitstream.write(coded(1, n_markers, n_markers, dim, Shape(0, 1.0, np.zeros(dim, dtype=np.int64)), n_p=29))


def all_missing(n_markers: int = 65535, n_frames: int = 20) -> bytes:
    """65535 markers never valid over 20 frames: a 217-byte file that decodes to 31 MB of NaN.

    Legitimate under the expansion bound of spec §4 (3FP <= 65536 x size + 2^20).
    """
    return bitstream.write(coded(n_frames, n_markers, 0, 0, Shape(0, 1.0, np.zeros(0, dtype=np.int64))))


def labels_huge_content_size(seed: Path = VECTORS / "identity-gaps.bst") -> bytes:
    """A seed whose LABL zstd frame header declares 1 TiB of content (the real data is a few bytes)."""
    chunks = [(c.type, c.payload) for c in container.iter_chunks(seed.read_bytes()) if c.type != container.END]
    index = [t for t, _ in chunks].index(values.LABELS)
    labels = bitstream.read(seed.read_bytes()).coded.labels
    raw = ByteWriter()
    for label in labels:
        raw.text(label)
    blob = raw.getvalue()
    frame = zstandard.ZstdCompressor(write_content_size=True).compress(blob)
    assert frame[4] == 0x20, "expected a single-segment frame with a 1-byte content size"
    hostile = ZSTD_MAGIC + bytes([ZSTD_SINGLE_SEGMENT_FCS8]) + struct.pack("<Q", HUGE_CONTENT_SIZE) + frame[6:]
    payload = ByteWriter()
    payload.varint(len(blob))
    payload.raw(hostile)
    chunks[index] = (values.LABELS, payload.getvalue())
    return container.assemble(chunks)


def _with_chunk(chunk_type: str, payload: bytes, seed: Path = VECTORS / "identity-gaps.bst") -> bytes:
    """``seed`` with one more chunk before ``BEND`` (CRC-valid)."""
    chunks = [(c.type, c.payload) for c in container.iter_chunks(seed.read_bytes()) if c.type != container.END]
    return container.assemble([*chunks, (chunk_type, payload)])


def analogs_many_samples(n_samples: int = 1 << 22) -> bytes:
    """An ANLG chunk of one all-zero channel of 4 million samples: 32 bytes of rANS.

    ANLG's sample count is bounded by 2^31, not by the file size, so 392 bytes make
    the decoder decode 4 million symbols (300 MiB, 0.6 s) before it notices the
    count is not a multiple of the 12 frames.
    """
    channel = channels.Channel(channels.MODE_LATTICE, ints=np.zeros(n_samples, dtype=np.int64))
    return _with_chunk(extras.ANALOGS, channels.write_block([channel], n_samples))


def parameter_dimensions_overflow(dimension: int = 1024, ndim: int = 7) -> bytes:
    """A PARM integer parameter of shape 1024^7: the int64 product wraps to 0, numpy's reshape fails."""
    w = ByteWriter()
    w.varint(1)  # groups
    w.text("POINT")
    w.text("")
    w.u8(0)
    w.varint(1)  # parameters
    w.text("X")
    w.u8(extras.TYPE_INT)
    w.text("")
    w.u8(0)
    w.varint(ndim)
    for _ in range(ndim):
        w.varint(dimension)
    w.raw(bytes(2 * dimension))  # room, so that each dimension passes its "bytes remaining" limit
    blob = w.getvalue()
    payload = ByteWriter()
    payload.varint(len(blob))
    payload.raw(zstandard.ZstdCompressor(level=19).compress(blob))
    return _with_chunk(extras.PARAMETERS, payload.getvalue())


def copies_everywhere(n_markers: int = 65535, n_frames: int = 20) -> bytes:
    """:func:`all_missing` with a COPY chunk filling every sample of every marker but 0 from marker 0.

    65534 copies of 20 frames in a few bytes (the fields barely change): the
    decoder builds per-sample indices (1.3 million) before it finds that the
    sources are missing.
    """
    n = n_markers - 1
    ones = np.ones(n, dtype=np.int64)
    found = copies.Copies(
        dst=np.arange(1, n_markers),
        src=np.zeros(n, dtype=np.int64),
        lag=0 * ones,
        start=0 * ones,
        count=n_frames * ones,
        offset=np.zeros((n, 3), dtype=np.int64),
    )
    chunks = [(c.type, c.payload) for c in container.iter_chunks(all_missing(n_markers, n_frames))]
    return container.assemble([*chunks[:-1], (values.COPY, copies.payload(found))])


#: Regression file name -> builder.
BUILDERS: dict[str, Callable[[], bytes]] = {
    "labl-zstd-content-size.bst": labels_huge_content_size,
    "shap-identity-eye.bst": identity_many_markers,
    "shap-householder-slow.bst": stored_basis_large,
    "modl-component-levels.bst": many_component_levels,
    "expansion-all-missing.bst": all_missing,
    "anlg-unbounded-samples.bst": analogs_many_samples,
    "parm-dimensions-overflow.bst": parameter_dimensions_overflow,
    "copy-every-marker.bst": copies_everywhere,
}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help=f"(re)write the files into {REGRESSIONS}")
    args = parser.parse_args(argv)
    for name, build in BUILDERS.items():
        data = build()
        if args.write:
            (REGRESSIONS / name).write_bytes(data)
        print(f"{len(data):6d}  {name}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

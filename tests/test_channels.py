"""Channel blocks (spec §12) read as a whole: the same channels, and the same refusals, as one by one."""

from __future__ import annotations

import sys

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import bstcodec
from bstcodec.coding import channels, entropy
from bstcodec.format.binary import ByteReader

#: A header's fields start this many bytes into it: mode, scale, gen, offset (u8, f64, f64, i64).
SCALE_AT, GEN_AT, OFFSET_AT, HEADER_SIZE = 1, 9, 17, 25
N = 64


def _block(seed: int, n_channels: int) -> tuple[bytes, np.ndarray]:
    """A channel block of every mode, and its channels' samples."""
    rng = np.random.default_rng(seed)
    rows = []
    for c in range(n_channels):
        kind = c % 4
        if kind == 0:
            rows.append(rng.integers(-3000, 3000, N) * 0.5)
        elif kind == 1:
            rows.append(np.float32(rng.normal(0, 10, N)).astype(np.float64))
        elif kind == 2:
            rows.append(rng.standard_cauchy(N))
        else:
            rows.append(np.float32(rng.choice(rng.normal(0, 5, 3), N)).astype(np.float64))
    data = np.array(rows).reshape(n_channels, N)
    chans = [channels.fit_channel(row, [(0.5, 1.0, 0)]) for row in data]
    return channels.write_block(chans, N), data


def _read(block: bytes, base: int = 1000) -> list[channels.Channel]:
    with entropy.symbol_budget(len(block)):
        return channels.read_block(ByteReader(block, base, "ANLG"))


@given(seed=st.integers(0, 2**32 - 1), n_channels=st.integers(0, 9))
def test_a_block_reads_back_bit_for_bit(seed, n_channels):
    block, data = _block(seed, n_channels)
    chans = _read(block)
    assert len(chans) == n_channels
    got = channels.block_values(chans, N)
    assert got.shape == data.shape and np.array_equal(got.view(np.uint64), data.view(np.uint64))
    for ch, row in zip(chans, data, strict=True):  # one channel alone: the same samples
        assert np.array_equal(channels.values(ch).view(np.uint64), row.view(np.uint64))


@pytest.mark.parametrize(
    ("channel", "field", "raw", "message"),
    [
        (1, 0, b"\x07", "unknown channel mode 7"),
        (2, SCALE_AT, np.float64(np.inf).tobytes(), "channel scale must be finite"),
        (3, GEN_AT, np.float64(np.nan).tobytes(), "channel gen scale must be finite"),
    ],
)
def test_a_bad_header_is_refused_at_its_field(channel, field, raw, message):
    """The headers are read as one array when they are well formed; a bad one is still refused
    where the format's order puts it (the first bad field of the first bad channel)."""
    block, _ = _block(0, 5)
    start = 2  # the two varints (5 channels, 64 samples) take a byte each
    at = start + channel * HEADER_SIZE + field
    broken = block[:at] + raw + block[at + len(raw) :]
    with pytest.raises(bstcodec.FormatError, match=message) as err:
        _read(broken)
    assert err.value.offset == 1000 + at + len(raw)  # just past the field, as a one-by-one read reports


def test_truncated_headers_are_refused():
    block, _ = _block(0, 5)
    with pytest.raises(bstcodec.FormatError, match="needs"):
        _read(block[: 2 + 3 * HEADER_SIZE + 4])


def test_each_zstd_trial_is_compressed_once(monkeypatch):
    """A channel's zstd trials are the only compressions: one fast probe per prediction order and
    the probe's best at the archival level. The block reuses that frame, and a plan found while
    fitting is kept for writing."""
    calls = []
    compress = channels.compress
    monkeypatch.setattr(channels, "compress", lambda blob, *level: calls.append(level) or compress(blob, *level))
    repeated = np.tile(np.random.default_rng(0).integers(-30000, 30000, 97), 40)  # zstd finds the repeats
    ch = channels.fit_channel(repeated * 0.5, [(0.5, 1.0, 0)])
    block = channels.write_block([ch], len(repeated))
    assert calls == [(channels.ZSTD_PROBE_LEVEL,)] * len(channels.ORDERS) + [()]
    assert ch.mode == channels.MODE_LATTICE and ch.plan.coding == channels.CODING_ZSTD
    got = channels.block_values(_read(block), len(repeated))[0]
    assert np.array_equal(got, repeated * 0.5)


def _adc_block(seed: int) -> tuple[bytes, np.ndarray]:
    """One float32 channel of ADC counts scaled to volts with a non-integer offset: pcodec's (coding 2)."""
    rng = np.random.default_rng(seed)
    v = np.float32((rng.integers(-30000, 30000, 4 * N) + 0.47) * (10 / 2**16)).astype(np.float64)
    ch = channels.coded_channel(v, [(1.0, 1.0, 0)])
    assert channels._best_coding(ch).coding == channels.CODING_PCODEC
    return channels.write_block([ch], len(v)), v


def test_pcodec_coding_reads_back_bit_for_bit():
    block, v = _adc_block(1)
    (ch,) = _read(block)
    assert np.array_equal(channels.values(ch).view(np.uint64), v.view(np.uint64))


def test_pcodec_coding_is_refused_before_format_5():
    """Coding 2 came with format 5.0: a 4.x file's channel block may not use it."""
    block, _ = _adc_block(2)
    with entropy.symbol_budget(len(block)), pytest.raises(bstcodec.FormatError, match="coding"):
        channels.read_block(ByteReader(block, 0, "ANLG"), major=4)


@given(data=st.data())
def test_damaged_pcodec_data_is_refused_or_exact_in_size(data):
    """Any byte of the pcodec file changed, cut or extended: a FormatError, or N samples (never a crash)."""
    block, v = _adc_block(3)
    payload = bytearray(block)
    tail = data.draw(st.integers(1, 200))  # (the pcodec file is the block's last bytes)
    kind = data.draw(st.sampled_from(["byte", "truncate"]))
    if kind == "byte":
        payload[len(payload) - tail] = data.draw(st.integers(0, 255))
    else:
        payload = payload[: len(payload) - tail]
    try:
        chans = _read(bytes(payload))
    except bstcodec.FormatError:
        return
    assert channels.values(chans[0]).shape == v.shape


@given(
    seed=st.integers(0, 2**32 - 1),
    hold=st.sampled_from(channels.HOLDS),
    phase=st.integers(0, 3),
    n=st.integers(2 * max(channels.HOLDS), 300),
)
def test_a_held_channel_is_found_and_reads_back_bit_for_bit(seed, hold, phase, n):
    """Samples repeated in groups of h (sample and hold, any phase): stored once per group, exact."""
    phase %= hold
    rng = np.random.default_rng(seed)
    values = np.float32(rng.normal(0, 3, n // hold + 2)).astype(np.float64)
    v = values[channels.groups(n, hold, phase)]
    ch = channels.coded_channel(v, [(1.0, 1.0, 0)])
    assert (ch.hold, ch.phase) == channels.find_hold(ch.ints)
    assert len(channels.held_ints(ch)) == channels.group_count(n, ch.hold, ch.phase)
    if len(np.unique(values)) == len(values):  # (no accidental repeats: the hold found is the one made)
        assert (ch.hold, ch.phase) == (hold, phase)
    (back,) = _read(channels.write_block([ch], n))
    assert np.array_equal(channels.values(back).view(np.uint64), v.view(np.uint64))


def test_a_channel_that_breaks_its_groups_once_is_not_held():
    v = np.repeat(np.arange(50, dtype=np.float64), 2)
    v[37] += 0.5
    assert channels.find_hold(channels.fit_channel(v, [(1.0, 1.0, 0)]).ints) == (1, 0)


def test_a_bad_hold_is_refused():
    """h - 1 above 15, a phase not below h, or a raw channel held: FormatErrors."""
    v = np.repeat(np.float32(np.arange(40) * 0.25).astype(np.float64), 2)
    ch = channels.coded_channel(v, [(1.0, 1.0, 0)])
    for hold, phase in ((channels.MAX_HOLD + 1, 0), (2, 2)):
        ch.hold, ch.phase, ch.plan = hold, phase, None
        with pytest.raises((bstcodec.FormatError, ValueError)):
            _read(channels.write_block([ch], len(v)))


def test_without_pcodec_encoding_goes_on_and_decoding_says_what_to_install(monkeypatch):
    """pcodec missing (a broken install): the encoder codes the channel another way; a file that
    uses it is refused with the package to install, not an ImportError."""
    block, _ = _adc_block(4)
    monkeypatch.setitem(sys.modules, "pcodec", None)  # (an import of it now raises ImportError)
    monkeypatch.setitem(sys.modules, "pcodec.standalone", None)
    with pytest.raises(bstcodec.UnsupportedError, match="pip install"):
        _read(block)
    rng = np.random.default_rng(4)
    v = np.float32((rng.integers(-30000, 30000, 4 * N) + 0.47) * (10 / 2**16)).astype(np.float64)
    ch = channels.coded_channel(v, [(1.0, 1.0, 0)])
    assert channels._best_coding(ch).coding != channels.CODING_PCODEC
    (back,) = _read(channels.write_block([ch], len(v)))
    assert np.array_equal(channels.values(back).view(np.uint64), v.view(np.uint64))

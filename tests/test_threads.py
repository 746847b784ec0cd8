"""The codec's threads (bstcodec.threads): the same results with one thread as with several."""

from __future__ import annotations

import contextvars
import multiprocessing

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bstcodec
from bstcodec import threads
from bstcodec.coding import entropy
from bstcodec.format import bitstream, container, values
from bstcodec.format.binary import ByteReader
from bstcodec.model import bases, budget
from bstcodec.model import bilinear as model

_probe: contextvars.ContextVar[str] = contextvars.ContextVar("probe", default="unset")


@pytest.fixture
def n_threads():
    """Set the thread count for one test; the default afterwards."""
    yield threads.set_threads
    threads.set_threads(None)


def _long_motion() -> bstcodec.Motion:
    """3000 frames x 40 markers mixing 60 random walks: a PCA basis of about 60 components, so
    that products and transforms are large enough to split (and no mask-adaptive runs)."""
    rng = np.random.default_rng(3)
    walks = np.cumsum(rng.normal(0, 1.0, (3000, 60)), axis=0)
    pts = (walks @ rng.normal(0, 1.0, (60, 120))).reshape(3000, 40, 3) + rng.normal(0, 300, (1, 40, 3))
    pts += rng.normal(0, 0.3, pts.shape)
    pts[100:140, 5] = np.nan
    return bstcodec.Motion(pts, [f"m{i}" for i in range(40)], 100.0)


MOTION = _long_motion()
#: In one segment: coefficients decoded in the background (more than BACKGROUND_SEGMENT_BYTES).
LONG = bstcodec.encode(MOTION, rmse=0.5, segment=3000)
LONG_CHUNKS = list(container.iter_chunks(LONG))


def test_the_long_file_takes_the_threaded_paths():
    """The fixture exercises what it is for: a split synthesis, a decode on two threads, a ranking on two."""
    coded = bitstream.read(LONG).coded
    coef = sum(len(c.payload) for c in LONG_CHUNKS if c.type == values.COEFFICIENTS)
    assert len(coded.segments) == 1 and coef >= values.BACKGROUND_SEGMENT_BYTES
    assert coded.shape.kind != values.SHAPE_IDENTITY and not coded.flags & values.FLAG_RUNS
    rows, ks = coded.header.n_frames, coded.ks
    assert threads.parts(rows, rows * (ks + 1) * coded.dim) == threads.MAX_PARTS
    # The encoder's transform of the centred data and its projection on the PCA basis are split too.
    assert threads.parts(coded.dim, rows * coded.dim * bases.DCT_WORK_PER_SAMPLE) > 1
    assert threads.parts(rows, rows * coded.dim * coded.dim) > 1
    # And the encoder's independent steps run in two threads.
    assert MOTION.points.size >= budget.PARALLEL_VALUES


@pytest.mark.parametrize("count", [1, 2, 3])
def test_decoded_points_do_not_depend_on_the_threads(n_threads, count):
    coded = bitstream.read(LONG).coded
    n_threads(1)
    one, synthesis = bstcodec.decode(LONG).points, model.synthesize_modelled(coded)
    n_threads(count)
    np.testing.assert_array_equal(bstcodec.decode(LONG).points, one)
    np.testing.assert_array_equal(model.synthesize_modelled(coded), synthesis)


@pytest.mark.parametrize("options", [{"rmse": 0.5, "segment": 3000}, {"rmse": 1.0}, {"bytes": 20000}])
def test_encoded_bytes_do_not_depend_on_the_threads(n_threads, options):
    """The same file on a machine of one core and one of many (the parts depend on the work only)."""
    n_threads(1)
    one = bstcodec.encode(MOTION, **options)
    n_threads(2)
    assert bstcodec.encode(MOTION, **options) == one


def _outcome(data: bytes) -> tuple[str, int | None] | np.ndarray:
    try:
        return bstcodec.decode(data).points
    except bstcodec.FormatError as exc:
        return str(exc), exc.offset


@settings(max_examples=30)
@given(kind=st.sampled_from(["MASK", "SHAP", "COEF"]), data=st.data())
def test_refusals_do_not_depend_on_the_threads(kind, data):
    """A damaged mask, shape or coefficient chunk (valid CRC): the same error, at the same offset,
    or the same points, whether the coefficients are decoded in the background or not."""
    index = next(i for i, c in enumerate(LONG_CHUNKS) if c.type == kind)
    payload = bytearray(LONG_CHUNKS[index].payload)
    pos = data.draw(st.integers(0, len(payload) - 1))
    payload[pos] ^= 1 << data.draw(st.integers(0, 7))
    parts = [(c.type, bytes(payload) if i == index else c.payload) for i, c in enumerate(LONG_CHUNKS[:-1])]
    damaged = container.assemble(parts)
    try:
        threads.set_threads(1)
        alone = _outcome(damaged)
        threads.set_threads(2)
        both = _outcome(damaged)
    finally:
        threads.set_threads(None)
    if isinstance(alone, np.ndarray):
        np.testing.assert_array_equal(both, alone)
    else:
        assert both == alone


@pytest.mark.parametrize("mask_too", [False, True])
def test_a_coefficient_head_error_comes_after_the_mask_error(n_threads, mask_too):
    """The COEF chunk's segment heads are read before the mask (on the calling thread, while the
    coefficients go to the background): an error there still comes after the mask's, as in the file."""
    chunks = {c.type: c.payload for c in LONG_CHUNKS[:-1]}
    chunks[values.COEFFICIENTS] = b"\x7f" + chunks[values.COEFFICIENTS][1:]  # first segment 127 of 1
    if mask_too:
        chunks[values.MASK] = b"\x05"  # (5 stream bytes declared, none there)
    damaged = container.assemble(list(chunks.items()))
    outcomes = []
    for count in (1, 2):
        n_threads(count)
        outcomes.append(_outcome(damaged))
    assert outcomes[0] == outcomes[1]
    message = outcomes[0][0]
    assert ("MASK" in message) == mask_too and ("first segment" in message) != mask_too, message


@pytest.mark.parametrize("count", [1, 2])
def test_a_coefficient_error_comes_after_the_mask_error(n_threads, count):
    """The coefficients are decoded on the calling thread while another reads the mask: when both
    are damaged, the mask's error still comes first, as in the file."""
    chunks = {c.type: c.payload for c in LONG_CHUNKS[:-1]}
    coef = bytearray(chunks[values.COEFFICIENTS])
    coef[len(coef) // 3 : len(coef) // 2] = bytes(len(coef) // 2 - len(coef) // 3)  # words of the stream zeroed
    chunks[values.COEFFICIENTS] = bytes(coef)
    n_threads(count)
    coef_only = _outcome(container.assemble(list(chunks.items())))
    chunks[values.MASK] = b"\x05"  # (5 stream bytes declared, none there)
    both = _outcome(container.assemble(list(chunks.items())))
    # (refused by the coefficients' read itself, after the segment heads)
    assert not isinstance(coef_only, np.ndarray) and "segment symbols" in coef_only[0], coef_only
    assert "MASK" in both[0], both


def test_run_parts_covers_every_item_once(n_threads):
    n_threads(2)
    seen = np.zeros(1001, dtype=np.int64)

    def mark(a: int, b: int) -> None:
        seen[a:b] += 1

    threads.run_parts(mark, len(seen), 10 * threads.MIN_WORK_PER_PART)
    assert (seen == 1).all()
    ranges = []

    def weighed(a: int, b: int) -> None:
        seen[a:b] += 1
        ranges.append((a, b))

    weights = np.r_[np.ones(1000), 1000.0]  # (the last item weighs as much as all the others)
    threads.run_parts(weighed, len(seen), 10 * threads.MIN_WORK_PER_PART, weights)
    assert (seen == 2).all() and sorted(ranges) == [(0, 1000), (1000, 1001)]
    assert threads.parts(len(seen), threads.MIN_WORK_PER_PART) == 1  # too little work to split


@pytest.mark.parametrize("side_by_side", [True, False])
def test_run_each_gives_every_outcome_in_order(n_threads, side_by_side):
    """run_each: each item once, its value or its Exception in the item's place, in the caller's
    context; side by side, two items run at once (a barrier only two threads together pass)."""
    import threading

    n_threads(2)
    together = threading.Barrier(2, timeout=30)
    seen = []

    def fn(i: int) -> str:
        seen.append(i)
        if i < 2 and side_by_side:
            together.wait()  # items 0 and 1: the calling thread and the other, at once
        if i % 3 == 2:
            raise ValueError(f"item {i}")
        return f"{_probe.get()} {i}"

    token = _probe.set("caller")
    try:
        out = threads.run_each(fn, list(range(8)), side_by_side=side_by_side)
    finally:
        _probe.reset(token)
    assert sorted(seen) == list(range(8))
    for i, value in enumerate(out):
        if i % 3 == 2:
            assert isinstance(value, ValueError) and str(value) == f"item {i}"
        else:
            assert value == f"caller {i}"


def test_run_each_raises_an_interrupt(n_threads):
    """An exception that is not an Exception (an interrupt) in any item is raised, not returned."""
    n_threads(2)

    def fn(i: int) -> int:
        if i == 3:
            raise KeyboardInterrupt
        return i

    with pytest.raises(KeyboardInterrupt):
        threads.run_each(fn, list(range(6)))


def test_the_encoder_solves_the_long_recording_s_candidates_side_by_side(n_threads, monkeypatch):
    """At 1 mm the long recording has several candidate plans, solved by run_each side by side
    (test_encoded_bytes_do_not_depend_on_the_threads checks the bytes on one thread and two)."""
    calls = []
    real = threads.run_each

    def spy(fn, items, side_by_side=True):
        calls.append((len(items), side_by_side))
        return real(fn, items, side_by_side)

    monkeypatch.setattr(threads, "run_each", spy)
    n_threads(2)
    bstcodec.encode(MOTION, rmse=1.0)
    assert any(n > 1 and both for n, both in calls), calls


@pytest.mark.parametrize("count", [1, 2])
def test_background_keeps_the_context_and_the_error(n_threads, count):
    n_threads(count)
    token = _probe.set("caller")
    try:
        assert threads.Background(_probe.get).result() == "caller"
        job = threads.Background(int, "not a number")
        job.wait()
        with pytest.raises(ValueError):
            job.result()
    finally:
        _probe.reset(token)


def test_thread_count_settings(n_threads, monkeypatch):
    monkeypatch.setenv(threads.THREADS_ENV, "1")
    assert threads.thread_count() == 1
    n_threads(3)
    assert threads.thread_count() == 3
    with pytest.raises(ValueError):
        threads.set_threads(0)


def test_a_budget_share_is_charged_back():
    """Reads in a share spend a copy of the budget, not the caller's; settling charges them to the
    caller's budget, and refuses what exceeds it."""
    where = ByteReader(b"")
    with entropy.symbol_budget(0):
        total = entropy.SYMBOLS_ALLOWANCE
        share = entropy.BudgetShare()
        share.run(entropy.charge, total - 100, where, "coefficients")  # the share alone: within the budget
        entropy.charge(200, where, "mask")  # the caller's reads do not see the share's spending
        with pytest.raises(bstcodec.FormatError, match="exceed"):
            share.settle(where, "coefficients")
        with pytest.raises(bstcodec.FormatError, match="exceed"):
            entropy.BudgetShare().run(entropy.charge, total, where, "coefficients")


def _decode_in_child(queue) -> None:
    queue.put(bstcodec.decode(LONG).points.shape)


@pytest.mark.skipif("fork" not in multiprocessing.get_all_start_methods(), reason="no fork on this system")
def test_a_forked_child_decodes_with_its_own_threads(n_threads):
    """After the parent's pools have run, a forked child (multiprocessing's default on Linux) gets
    new ones: its decode finishes instead of waiting for threads it does not have."""
    n_threads(2)
    bstcodec.decode(LONG)  # the parent's pools now hold threads
    context = multiprocessing.get_context("fork")
    queue = context.Queue()
    child = context.Process(target=_decode_in_child, args=(queue,))
    child.start()
    child.join(timeout=60)
    alive = child.is_alive()
    if alive:
        child.kill()
    assert not alive and child.exitcode == 0
    assert queue.get(timeout=5) == (MOTION.n_frames, MOTION.n_markers, 3)

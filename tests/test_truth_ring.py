"""The truth ring (bench/hardware/truth_tap.py): every slot kept answers exactly what was
written for it, across the wrap and across a process boundary; older slots answer None."""

from __future__ import annotations

import multiprocessing

import numpy as np

from bench.hardware.truth_tap import _SPARE_SLOTS, TruthRing


def _blocks(rng: np.random.Generator, total: int):
    first = 0
    while first < total:
        n = int(rng.integers(1, 5000))
        c_rn = rng.normal(size=(n, 3, 3))
        yield first, c_rn, rng.normal(size=n), rng.normal(size=n)
        first += n


def test_every_kept_slot_is_what_was_written_and_older_ones_are_gone():
    """Slots read together (``truths_at_slots``), each checked against what was
    written for it."""
    rng = np.random.default_rng(7)
    ring = TruthRing(1000)
    written: dict[int, tuple] = {}
    for first, c_rn, inner, outer in _blocks(rng, 60_000):
        ring.add(first, c_rn, inner, outer)
        for i in range(len(inner)):
            written[first + i] = (c_rn[i], inner[i], outer[i])
        end = first + len(inner)
        assert ring.end_slot() == end
        slots = rng.integers(max(0, end - ring.size - 50), end + 5, size=40)
        batch = ring.truths_at_slots(slots)  # one read of all: the same as one by one
        for slot, got in zip(slots, batch):
            assert (got is None) == (ring.truth_at_slot(int(slot)) is None)
            if slot >= end or slot < end - ring.size:
                assert got is None
            else:
                c, a, b = written[int(slot)]
                assert np.array_equal(got["c_rn"], c)
                assert got["inner_deg"] == a and got["outer_deg"] == b
    assert ring.size == 1000 + _SPARE_SLOTS


def _write(ring: TruthRing) -> None:
    ring.add(0, np.full((10, 3, 3), 2.0), np.arange(10.0), -np.arange(10.0))


def test_a_ring_made_with_a_context_is_read_here_as_a_forked_process_wrote_it():
    ctx = multiprocessing.get_context("fork")
    ring = TruthRing(100, context=ctx)
    p = ctx.Process(target=_write, args=(ring,))
    p.start()
    p.join(30)
    assert p.exitcode == 0
    got = ring.truth_at_slot(7)
    assert got is not None and got["inner_deg"] == 7.0 and got["outer_deg"] == -7.0
    assert np.array_equal(got["c_rn"], np.full((3, 3), 2.0))
    assert ring.truth_at_slot(10) is None


def test_a_writer_killed_holding_the_lock_leaves_no_truth_and_no_hang():
    """The device process killed inside ``add`` never releases the ring's lock: a read
    then finds no truth within a second instead of waiting for ever."""
    import time

    ctx = multiprocessing.get_context("fork")
    ring = TruthRing(100, context=ctx)
    ring.add(0, np.tile(np.eye(3), (10, 1, 1)), np.zeros(10), np.zeros(10))
    assert ring.truth_at_slot(5) is not None
    ring._lock.acquire()  # what a writer killed mid-write leaves behind

    t0 = time.monotonic()
    assert ring.truth_at_slot(5) is None
    assert time.monotonic() - t0 < 5.0

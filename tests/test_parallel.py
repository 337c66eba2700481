"""Work units on the pool: chunks, longest-first order from learned costs, per-thread torch."""

from __future__ import annotations

import itertools
import threading
import time

import pytest
import torch

from ecnn.parallel import CHUNK, UnitPool


@pytest.mark.parametrize("n", [0, 1, 15, 16, 100, 1000])
def test_chunks_cover_the_candidates_in_forward_batches(n):
    pool = UnitPool(workers=2, threads=1)
    parts = pool.chunks(n)
    assert parts[0].start == 0 and parts[-1].stop == n
    assert all(a.stop == b.start for a, b in itertools.pairwise(parts))
    assert all((p.stop - p.start) % CHUNK == 0 for p in parts[:-1])
    if n >= 1000:
        assert len(parts) >= 8  # enough pieces to balance two workers


def test_units_are_ordered_longest_first_after_one_call():
    pool = UnitPool(workers=2, threads=1)
    units = [(0, None), (1, slice(0, 2)), (1, slice(2, 10)), (2, None)]
    costs = {0: 0.002, 1: 0.003, 2: 0.05}

    def work(unit):
        member, part = unit
        time.sleep(costs[member] * (1 if part is None else part.stop - part.start))
        return unit

    assert pool.order(units) == units  # nothing measured yet: given order
    assert pool.run(work, units) == units  # results in the units' order
    assert pool.order(units) == [(2, None), (1, slice(2, 10)), (1, slice(0, 2)), (0, None)]
    pool.close()


def test_workers_run_on_their_own_thread_count_and_leave_the_callers_alone():
    before = torch.get_num_threads()
    threads = 1 if before > 1 else 2
    pool = UnitPool(workers=2, threads=threads)
    try:
        seen = pool.run(
            lambda _: (threading.current_thread().name, torch.get_num_threads()),
            [(k, None) for k in range(8)],
        )
        assert {count for _, count in seen} == {threads}
        assert all(name.startswith("ecnn-expert") for name, _ in seen)
        assert torch.get_num_threads() == before
        out = []
        t = threading.Thread(target=lambda: out.append(torch.get_num_threads()))
        t.start()
        t.join()
        assert out == [before]  # new threads still start with the caller's count
    finally:
        pool.close()


def test_units_submitted_without_learning_leave_the_costs_alone():
    pool = UnitPool(workers=2, threads=1)
    try:
        units = [(0, slice(0, 4)), (1, None)]
        futures = pool.submit(lambda u: u[0], units, learn=False)
        assert [f.result() for f in futures] == [0, 1]
        assert all(pool.expected(u) == float("inf") for u in units)  # nothing measured
        pool.run(lambda u: u[0], units)
        assert all(pool.expected(u) < float("inf") for u in units)
    finally:
        pool.close()

"""The local backend of `sli.train.processes`: ordered maps and worker groups over real worker
processes, and workers that die are reported, not waited on forever."""

from __future__ import annotations

import os

import pytest

from sli.train.processes import WorkerLost, Workers, map_ordered, start_group


def _square_plus(offset: int, item: int) -> int:
    return item * item + offset


def test_map_keeps_item_order_over_processes_and_in_process():
    items = list(range(23))
    expected = [i * i + 5 for i in items]
    for workers in (1, Workers(2), 3):
        got = list(map_ordered(workers, int, (5,), _square_plus, items, chunk=2))
        assert got == expected, workers


def _exit_now() -> None:
    os._exit(3)  # a worker killed mid-map, as the OOM killer would


def test_a_worker_process_that_dies_in_a_map_is_reported():
    with pytest.raises(WorkerLost, match="worker process died"):
        list(map_ordered(2, _exit_now, (), _square_plus, list(range(6))))


class Counter:
    def __init__(self, start: int):
        self.value = start

    def add(self, k: int) -> tuple[int, int]:
        self.value += k
        return self.value, os.getpid()

    def fail(self) -> None:
        raise ValueError("bad request")

    def die(self) -> None:
        os._exit(3)


def test_a_group_keeps_each_workers_state_and_reports_errors_and_deaths():
    group = start_group(2, Counter, [(10,), (20,)])
    try:
        first = group.call("add", [(1,), (2,)])
        second = group.call("add", [(1,), (2,)])
        assert [v for v, _ in first] == [11, 22] and [v for v, _ in second] == [12, 24]
        pids = {p for _, p in first}
        assert len(pids) == 2 and os.getpid() not in pids
        with pytest.raises(ValueError, match="bad request"):  # raised as if called here
            group.call("fail", [(), ()])
        assert [v for v, _ in group.call("add", [(0,), (0,)])] == [12, 24]
        with pytest.raises(WorkerLost, match="worker process 0 died"):
            group.call("die", [(), ()])
    finally:
        group.close()
    local = start_group(0, Counter, [(1,)])
    assert local.call("add", [(1,)]) == [(2, os.getpid())]

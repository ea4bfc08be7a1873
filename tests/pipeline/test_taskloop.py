"""The driver's one scheduling loop (qdgset.pipeline.taskloop) on a fake executor: results in
submission order, lost tasks resubmitted until their attempts run out, capacity respected."""

from __future__ import annotations

import concurrent.futures as cf

from qdgset.pipeline.executors import Executor, InlineExecutor
from qdgset.pipeline.taskloop import TaskLoop


class Lost(Exception):
    pass


class FlakyExecutor(InlineExecutor):
    """Runs tasks inline; a task named in ``lose`` loses its worker that many times."""

    def __init__(self, lose: dict[str, int]) -> None:
        self.lose = dict(lose)
        self.recovered = 0
        self.submitted: list[str] = []

    @property
    def capacity(self) -> int:
        return 2

    def submit(self, fn, arg, key):
        self.submitted.append(key.rsplit("-", 1)[0])
        if self.lose.get(arg, 0) > 0:
            self.lose[arg] -= 1
            fut: cf.Future = cf.Future()
            fut.set_exception(Lost(arg))
            return fut
        return super().submit(fn, arg, key)

    def is_lost(self, exc):
        return isinstance(exc, Lost)

    def recover(self, futures=None):
        self.recovered += 1


def _run(ex, names):
    loop = TaskLoop(ex, lambda a: {"ok": a != "bad", "value": a.upper()}, key=lambda n, k: f"t-{n}-{k}")
    queue = list(names)
    got, resubmitted, peak = [], [], [0]

    def fill():
        while queue and loop.has_room():
            loop.submit(queue[0], queue.pop(0))
        peak[0] = max(peak[0], len(loop.inflight))

    loop.run(
        fill=fill,
        on_result=lambda t, r: got.append((t.name, t.attempt, r)),
        on_error=lambda t, e: None if ex.is_lost(e) else {"ok": False, "error": str(e)},
        give_up=lambda t, e: {"ok": False, "error": f"lost {t.attempt} times"},
        on_resubmit=lambda t, e: resubmitted.append(t.name),
    )
    return got, resubmitted, peak[0]


def test_results_in_order_and_lost_tasks_resubmitted():
    ex = FlakyExecutor({"b": 1, "d": 5})
    got, resubmitted, peak = _run(ex, ["a", "b", "c", "d"])
    assert peak <= ex.capacity
    assert [g[0] for g in got if g[0] in ("a", "c")] == ["a", "c"]
    by = {name: (attempt, res) for name, attempt, res in got}
    assert by["a"] == (1, {"ok": True, "value": "A"})
    assert by["b"] == (2, {"ok": True, "value": "B"})  # lost once, done on its second attempt
    assert by["d"] == (Executor.max_attempts, {"ok": False, "error": f"lost {Executor.max_attempts} times"})
    assert sorted(resubmitted) == ["b"] + ["d"] * (Executor.max_attempts - 1)
    assert ex.recovered >= 1
    assert "t-b-2" in ex.submitted and f"t-d-{Executor.max_attempts}" in ex.submitted


def test_on_empty_can_add_work():
    ex = FlakyExecutor({})
    loop = TaskLoop(ex, lambda a: {"ok": True, "value": a}, key=lambda n, k: n)
    extra = ["late"]
    got = []

    def on_empty():
        if extra:
            loop.submit(extra[0], extra.pop())
            return True
        return False

    loop.run(fill=lambda: None, on_result=lambda t, r: got.append(t.name), on_error=lambda t, e: None,
             give_up=lambda t, e: {}, on_empty=on_empty)
    assert got == ["late"]

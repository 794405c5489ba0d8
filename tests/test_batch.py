"""Batch scheduling: the next chunk is made ready while the one before runs, and nothing changes.

``run_batch`` resolves and queues chunk ``k + 1`` on its own thread while the
pool's threads integrate chunk ``k``, and reports each chunk in order; the
runs must be those of one chunk at a time, and a batch stopped early must not
run the chunks it had queued.
"""

import importlib
import threading
import time

import numpy as np
import pytest

import visctrl as vc
from visctrl.run.batch import compiled_for, run_batch

batch = importlib.import_module("visctrl.run.batch")

BASE = vc.Scenario.paper().replace(simulation={"duration": 0.1})


def _cases(n: int) -> list[dict]:
    return [{"camera": {"theta_deg": -170.0 + 340.0 * i / n}} for i in range(n)]


def test_the_next_chunk_is_resolved_while_the_one_before_runs(monkeypatch):
    events, lock = [], threading.Lock()
    resolve, group = batch._resolve, batch._run_group

    def resolving(compiled, item, *args):
        with lock:
            events.append(("resolve", item["camera"]["theta_deg"]))
        return resolve(compiled, item, *args)

    def slow_group(part, *args, **kwargs):
        with lock:
            events.append(("run", part[0][0]))
        time.sleep(0.3)  # long beside a resolve (well under a millisecond)
        out = group(part, *args, **kwargs)
        with lock:
            events.append(("ran", part[0][0]))
        return out

    monkeypatch.setattr(batch, "_resolve", resolving)
    monkeypatch.setattr(batch, "_run_group", slow_group)
    cases = _cases(6)
    runs = run_batch(compiled_for(BASE), cases, base=BASE, chunk=2, threads=1)
    assert [r.index for r in runs] == list(range(6)) and all(r.ok for r in runs)
    # Chunk 1's runs were resolved before chunk 0 had run, chunk 2's before chunk 1 had.
    first_ran = events.index(("ran", 0))
    second_ran = events.index(("ran", 2))
    resolved = [i for i, e in enumerate(events) if e[0] == "resolve"]
    assert resolved[2] < first_ran and resolved[4] < second_ran
    assert events.index(("run", 2)) > first_ran  # one thread: the chunks ran in turn


@pytest.mark.parametrize("threads", [1, 2])
def test_chunks_give_the_runs_of_one_call(threads):
    c = compiled_for(BASE)
    cases = _cases(7) + [{"camera": {"depth": 0.001}}]  # the last is refused
    one = run_batch(c, cases, base=BASE, chunk=len(cases), threads=threads)
    seen = []
    many = run_batch(c, cases, base=BASE, chunk=3, threads=threads, on_chunk=seen.append)
    assert [[r.index for r in part] for part in seen] == [[0, 1, 2], [3, 4, 5], [6, 7]]
    assert [r.index for r in many] == list(range(8))
    assert not many[-1].ok and many[-1].error == one[-1].error
    assert many[-1].error.startswith("camera.depth")
    for a, b in zip(one[:-1], many[:-1], strict=True):
        assert a.ok and b.ok
        assert a.metrics["err_final"] == b.metrics["err_final"]  # each run as it is alone
        assert a.metrics["ise"] == b.metrics["ise"]


def test_an_error_in_a_chunks_report_runs_none_of_the_chunks_queued(monkeypatch):
    group, started = batch._run_group, []

    def counted(part, *args, **kwargs):
        started.append(part[0][0])
        return group(part, *args, **kwargs)

    monkeypatch.setattr(batch, "_run_group", counted)

    def stop_after_the_first(runs):
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_batch(
            compiled_for(BASE), _cases(20), base=BASE, chunk=2, threads=1,
            on_chunk=stop_after_the_first,
        )  # fmt: skip
    # Chunk 0 reported (and raised) while chunk 1 was queued: at most those two ran.
    assert started[:1] == [0] and set(started) <= {0, 2}
    time.sleep(0.2)
    assert set(started) <= {0, 2}  # and nothing was started after the batch stopped


def test_a_batch_leaves_no_thread_behind():
    before = {t for t in threading.enumerate() if t.name.startswith("visctrl-batch")}
    runs = run_batch(compiled_for(BASE), _cases(5), base=BASE, chunk=2, threads=2)
    assert len(runs) == 5
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        left = {t for t in threading.enumerate() if t.name.startswith("visctrl-batch")} - before
        if not left:
            break
        time.sleep(0.01)
    assert not left
    assert np.isfinite([r.metrics["err_final"] for r in runs]).all()


@pytest.mark.parametrize("frame_rate", [None, 100.0])
@pytest.mark.parametrize("model", ["kinematic", "dynamic"])
def test_a_runs_vectors_are_those_of_casadis_own_calls_bit_for_bit(monkeypatch, model, frame_rate):
    # A batch makes each run's vectors per run (loop_values), the arm's
    # kinematics of one configuration through buffers rather than CasADi's
    # call: random cameras (scale, depth, theta), starts and, sampled, seeds.
    from visctrl.loops import loop_values
    from visctrl.model.kinematics import kinematics_functions
    from visctrl.studies.sweep import random_cases

    base = vc.Scenario.paper(model).replace(camera={"frame_rate": frame_rate})
    varied, cases = random_cases(base, 12, seed=5)
    cases = list(cases)
    assert {"theta_deg", "scale", "depth", "q0_0"} <= set(varied)
    assert ("seed" in cases[0]["camera"]) == (frame_rate is not None)
    scenarios = [base.replace(**o) for o in cases]
    fast = [loop_values(s) for s in scenarios]
    # Every shape but one configuration's goes through CasADi's call.
    monkeypatch.setattr(kinematics_functions(base.arm.link_lengths), "_shape", None)
    slow = [loop_values(s) for s in scenarios]
    for a, b in zip(fast, slow, strict=True):
        assert list(a) == list(b)
        for name in a:
            for u, v in zip(a[name], b[name], strict=True):
                assert u.dtype == v.dtype == float and np.array_equal(u, v)
    # The runs differ where their cameras and starts do.
    assert not np.array_equal(fast[0]["camera"][0], fast[1]["camera"][0])
    assert not np.array_equal(fast[0]["arm"][1], fast[1]["arm"][1])

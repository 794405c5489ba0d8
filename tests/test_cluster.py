"""Dask for sweeps: bad addresses refused at once, and no task waited for for ever.

The driver's tests run on an in-process ``LocalCluster`` (workers as threads),
which starts in a fraction of a second; the sweep's own Dask tests, with worker
processes killed, are in ``test_sweep.py``.
"""

import contextlib
import operator
import socket
import threading
import time

import pytest
from conftest import send_astray
from dask import distributed  # (the test extra installs it) imported before any clock

from visctrl.errors import ClusterError, UsageError
from visctrl.studies.cluster import TaskStalled, WorkerTimeout, connect, local_cluster, run_tasks

pytestmark = [pytest.mark.dask, pytest.mark.timeout(60)]


def _threads_settle(before: set, within: float = 2.0) -> set:
    """The threads started since ``before`` that are still running after ``within`` s."""
    deadline = time.monotonic() + within
    while True:
        extra = {t for t in threading.enumerate() if t not in before and t.is_alive()}
        if not extra or time.monotonic() > deadline:
            return extra
        time.sleep(0.02)


@contextlib.contextmanager
def _server(answer: bytes | None):
    """A loopback TCP server that sends ``answer`` to each caller (``None``: says nothing)."""
    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    listener.listen()
    listener.settimeout(0.1)
    stop = threading.Event()
    held = []

    def serve():
        while not stop.is_set():
            try:
                conn, _ = listener.accept()
            except OSError:
                continue
            held.append(conn)
            if answer is not None:
                with contextlib.suppress(OSError):
                    conn.sendall(answer)

    thread = threading.Thread(target=serve, daemon=True)
    thread.start()
    try:
        yield f"tcp://127.0.0.1:{listener.getsockname()[1]}"
    finally:
        stop.set()
        thread.join(timeout=5)
        for conn in held:
            conn.close()
        listener.close()


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    "address, message",
    [
        ("not an address", "missing port number"),
        ("tcp://host:notaport", "is not an address such as tcp://HOST:8786"),
        ("tcp://127.0.0.1:99999", "port 99999 is not between 1 and 65535"),
        ("http://127.0.0.1:8787", "unknown address scheme 'http'"),
        ("", "expected an address such as tcp://HOST:8786"),
    ],
)
def test_a_malformed_address_is_refused_without_connecting(address, message):
    before = set(threading.enumerate())
    start = time.monotonic()
    with pytest.raises(UsageError, match=f"^--scheduler: .*{message}"):
        connect(address, timeout=30)
    assert time.monotonic() - start < 0.5
    assert not _threads_settle(before, within=0)  # no thread was started


@pytest.mark.parametrize("answer", [None, b"HTTP/1.0 400 Bad Request\r\n\r\n"])
def test_nothing_or_something_else_at_the_address_fails_within_the_timeout(answer):
    before = set(threading.enumerate())
    with _server(answer) as address:
        start = time.monotonic()
        with pytest.raises(ClusterError, match="^--scheduler: ") as err:
            connect(address, timeout=1.0)
        assert time.monotonic() - start < 1.5
    if answer is None:
        assert "no Dask scheduler answered" in str(err.value)
        assert "within --connect-timeout 1 s" in str(err.value)
    assert "\n" not in str(err.value)
    assert not _threads_settle(before)  # no event loop left running


def test_nothing_listening_fails_within_the_timeout():
    before = set(threading.enumerate())
    address = f"tcp://127.0.0.1:{_free_port()}"
    start = time.monotonic()
    with pytest.raises(ClusterError, match="no Dask scheduler answered at 'tcp://127.0.0.1:"):
        connect(address, timeout=0.5)
    assert time.monotonic() - start < 1.5
    assert not _threads_settle(before)


@contextlib.contextmanager
def _local(n_workers: int):
    """A cluster of worker threads in this process and a client of it."""
    with local_cluster(n_workers, processes=False) as local:
        client = connect(local.scheduler_address, timeout=10)
        try:
            yield local, client
        finally:
            client.close(timeout=10)


@pytest.fixture(scope="module")
def cluster():
    """One worker thread in this process, and a client of it."""
    with _local(1) as both:
        yield both


def test_a_worker_is_not_a_scheduler(cluster):
    local, _ = cluster
    (worker,) = local.scheduler.workers
    with pytest.raises(ClusterError, match="is a Dask Worker, not a scheduler"):
        connect(worker, timeout=5)


def _run(client, tasks, **kwargs):
    done, notes = {}, []

    def on_done(tag, value, err):
        assert tag not in done  # once each
        done[tag] = err if err is not None else value

    start = time.monotonic()
    run_tasks(client, operator.pow, tasks, on_done, note=notes.append, **kwargs)
    return done, notes, time.monotonic() - start


def test_every_task_ends_once_with_its_value(cluster):
    _, client = cluster
    done, notes, _ = _run(client, [(i, (i, 2)) for i in range(12)], worker_timeout=5)
    assert done == {i: i * i for i in range(12)} and notes == []


def test_a_task_that_raises_ends_with_its_error(cluster):
    _, client = cluster
    done, _, _ = _run(client, [("bad", (0, -1)), ("good", (3, 2))], retries=0)
    assert isinstance(done["bad"], ZeroDivisionError) and done["good"] == 9


def test_a_task_held_where_no_worker_runs_it_is_submitted_again(cluster, monkeypatch):
    _, client = cluster
    send_astray(monkeypatch, lambda tag, tries: tag == "a" and tries < 1)
    done, notes, wall = _run(client, [("a", (2, 10))], worker_timeout=0.5)
    assert done == {"a": 1024}
    assert notes == [
        "'a': the scheduler held it as 'no-worker' for 0.5 s; submitted again (try 2 of 3)"
    ]
    assert 0.5 <= wall < 3


def test_a_task_that_no_worker_ever_runs_fails_by_name(cluster, monkeypatch):
    _, client = cluster
    astray = {"a": 3, "b": 1}
    send_astray(monkeypatch, lambda tag, tries: tries < astray[tag])
    done, notes, wall = _run(client, [("a", (2, 10)), ("b", (3, 3))], worker_timeout=0.5)
    # "b" went astray once, "a" on every try.
    assert done["b"] == 27 and isinstance(done["a"], TaskStalled)
    assert str(done["a"]) == (
        "no live Dask worker computed it (the scheduler held it as 'no-worker' for 0.5 s, "
        "on each of 3 tries)"
    )
    assert len(notes) == 3 and 1.0 <= wall < 6  # a's second and third tries, b's second


def test_no_worker_stops_within_the_worker_timeout():
    with _local(0) as (_, client):
        start = time.monotonic()
        with pytest.raises(WorkerTimeout, match=r"^--worker-timeout: no Dask worker for 0.5 s"):
            _run(client, [("a", (2, 2))], worker_timeout=0.5)
        assert time.monotonic() - start < 3


def test_a_result_lost_with_the_only_worker_is_not_waited_for():
    # The worker goes once "b" is computed and before it is fetched: its result
    # goes with it, and no worker is left to compute it again.
    with _local(1) as (local, client):
        ended = []

        def on_done(tag, value, err):
            ended.append(tag)
            if tag != "a":
                return
            deadline = time.monotonic() + 10
            while time.monotonic() < deadline and not any(
                ts.state == "memory" for ts in list(local.scheduler.tasks.values())
            ):
                time.sleep(0.005)
            (worker,) = local.workers.values()
            local.sync(worker.close, callback_timeout=10)

        start = time.monotonic()
        tasks = [("a", (2, 2)), ("b", (3, 2))]
        with pytest.raises(WorkerTimeout, match="no Dask worker for 0.5 s"):
            run_tasks(client, operator.pow, tasks, on_done, worker_timeout=0.5)
        assert time.monotonic() - start < 5
        assert ended == ["a"]


class _Stuck:
    """A ``LocalCluster`` whose start waits until ``released`` is set."""

    released = threading.Event()
    closed: list = []

    def __init__(self, **kwargs):
        if not self.released.wait(10):
            raise RuntimeError("never released")

    def close(self, timeout=None):
        self.closed.append(timeout)


def test_a_local_cluster_that_does_not_start_is_given_up_within_the_timeout(monkeypatch):
    monkeypatch.setattr(distributed, "LocalCluster", _Stuck)
    _Stuck.released.clear()
    _Stuck.closed.clear()
    start = time.monotonic()
    with pytest.raises(ClusterError, match=r"^local_cluster: 2 Dask worker\(s\) not started wi"):
        with local_cluster(2, timeout=0.3):
            pytest.fail("a cluster that did not start was given")
    assert time.monotonic() - start < 1.5
    _Stuck.released.set()  # it starts after all: closed, since nobody holds it
    deadline = time.monotonic() + 5
    while not _Stuck.closed and time.monotonic() < deadline:
        time.sleep(0.01)
    assert _Stuck.closed == [0.3]


def test_a_local_cluster_that_fails_to_start_says_why(monkeypatch):
    def refuse(**kwargs):
        raise OSError("no ports left")

    monkeypatch.setattr(distributed, "LocalCluster", refuse)
    with pytest.raises(ClusterError, match=r"failed to start \(OSError: no ports left\)$"):
        with local_cluster(1, timeout=5):
            pass


def test_a_local_cluster_whose_close_fails_is_left(monkeypatch):
    class Unclosable(_Stuck):
        def close(self, timeout=None):
            raise TimeoutError("its workers did not stop")

    monkeypatch.setattr(distributed, "LocalCluster", Unclosable)
    Unclosable.released.set()
    with local_cluster(1, timeout=5) as cluster:
        assert isinstance(cluster, Unclosable)


def test_a_local_cluster_runs_tasks_and_stops_its_threads():
    before = set(threading.enumerate())
    with local_cluster(1, processes=False, timeout=30) as cluster:
        client = connect(cluster.scheduler_address, timeout=10)
        try:
            assert client.submit(operator.mul, 6, 7).result(timeout=10) == 42
        finally:
            client.close(timeout=10)
    assert not _threads_settle(before, within=5)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"n_workers": -1}, "n_workers: expected a whole number >= 0, got -1"),
        ({"n_workers": 1.5}, "n_workers: expected a whole number >= 0, got 1.5"),
        ({"n_workers": True}, "n_workers: expected a whole number >= 0, got True"),
        ({"timeout": 0}, "timeout: "),
        ({"timeout": float("nan")}, "timeout: "),
    ],
)
def test_a_local_cluster_refuses_bad_arguments(kwargs, message):
    with pytest.raises(UsageError, match="^" + message.replace("(", r"\(")):
        with local_cluster(**kwargs):
            pass


def test_the_driver_waits_on_its_futures_own_status_within_its_poll():
    # The futures' status is read where it is kept, with no call into the
    # client's event loop (whose own wait has no bound): a wait ends at the
    # first task that ends, and at the latest after the poll.
    from types import SimpleNamespace

    from visctrl.studies.cluster import _Driver, _Task

    driver = _Driver(None, None, None, retries=0, worker_timeout=0.8, name=repr, note=print)
    futures = [SimpleNamespace(status="pending") for _ in range(3)]
    driver.pending = [_Task(i, (), future=f) for i, f in enumerate(futures)]
    start = time.monotonic()
    driver.wait()
    assert 0.9 * driver.poll <= time.monotonic() - start < driver.poll + 0.5
    futures[1].status = "finished"
    start = time.monotonic()
    driver.wait()
    assert time.monotonic() - start < 0.1

"""Dask distributed for sweeps: a scheduler reached or refused at once, and no wait without end.

A Dask sweep (``visctrl sweep --scheduler``) sends its chunks as Dask tasks.
Every wait on the cluster here is bounded: connecting (``--connect-timeout``),
each call to the scheduler and each result fetched (:data:`CALL_TIMEOUT`), and
closing the client (:data:`CLOSE_TIMEOUT`).  A task that no live worker will
compute is noticed within ``--worker-timeout`` (:func:`run_tasks`): with no
worker left the sweep stops (:class:`WorkerTimeout`); a task whose result was
lost with the worker that held it is computed again by the scheduler when a
worker is there; one that the scheduler holds where nothing runs it, or whose
result cannot be fetched, is submitted again, and reported failed
(:class:`TaskStalled`) after its last try.

A task that a live worker is still computing is waited for, however long it
takes: a chunk's time is its own.  A worker that stops answering is removed by
the scheduler (after its ``distributed.scheduler.worker-ttl``), and its tasks
then go to another worker or the no-worker clock starts.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time as _time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from typing import Any

from ..errors import ClusterError, UsageError
from ..scenario.bounds import check_seconds

__all__ = [
    "local_cluster",
    "connect",
    "close",
    "run_tasks",
    "WorkerTimeout",
    "TaskStalled",
    "CONNECT_TIMEOUT",
    "WORKER_TIMEOUT",
    "CALL_TIMEOUT",
    "CLOSE_TIMEOUT",
]

#: Seconds to wait for a Dask scheduler to answer (``--connect-timeout``).
CONNECT_TIMEOUT = 10.0

#: Seconds a task may go uncomputed, and a sweep without a worker (``--worker-timeout``).
WORKER_TIMEOUT = 60.0

#: Seconds at most that one call to the scheduler, or fetching one result, may take.
CALL_TIMEOUT = 10.0

#: Seconds closing a client may take.
CLOSE_TIMEOUT = 5.0

#: Seconds that starting, and closing, a :func:`local_cluster` may take.
LOCAL_TIMEOUT = 60.0

#: Seconds at most between two looks at the tasks.
POLL = 1.0

#: Seconds between two looks at the futures' own status while waiting for a
#: task to end.
WAKE = 0.01

#: Scheduler states of a task on its way to being computed: not stalled.
_ON_ITS_WAY = frozenset({"waiting", "queued", "processing"})

#: Schemes whose location is ``HOST:PORT``.
_HOST_PORT = frozenset({"tcp", "tls", "ws", "wss"})


class WorkerTimeout(TimeoutError):
    """A Dask sweep stopped: no worker (or no scheduler) was there for too long."""


class TaskStalled(TimeoutError):
    """A task that no live Dask worker computed, on each of its tries."""


def _one_line(err: BaseException) -> str:
    text = " ".join(str(err).split())
    return f"{type(err).__name__}: {text}" if text else type(err).__name__


# ----------------------------------------------------------------------------- connecting
def _checked_address(address) -> str:
    """``address`` if it reads as a Dask address, else a one-line error; no connection made."""
    from distributed.comm.addressing import parse_address, parse_host_port
    from distributed.comm.registry import get_backend

    example = "an address such as tcp://HOST:8786"
    if not isinstance(address, str) or not address.strip():
        raise UsageError(f"--scheduler: expected {example}, got {address!r}")
    try:
        scheme, location = parse_address(address.strip())
        get_backend(scheme)
        if scheme in _HOST_PORT:
            _, port = parse_host_port(location)
            if not 0 < port < 65536:
                raise ValueError(f"port {port} is not between 1 and 65535")
    except (ValueError, TypeError) as err:
        raise UsageError(f"--scheduler: {address!r} is not {example} ({err})") from None
    return address.strip()


def _identity(address: str, timeout: float) -> dict:
    """What the server at ``address`` says it is, asked on a private event loop.

    The question runs in a thread of its own, so that neither a caller's
    running event loop nor a server that never answers can hold this one for
    longer than ``timeout`` (the thread ends by its own timeout).
    """
    import asyncio

    from distributed.core import rpc
    from distributed.security import Security

    args = Security().get_connection_args("client")
    answer: dict = {}

    async def ask():
        async with rpc(address, timeout=timeout, connection_args=args) as server:
            return await server.identity()

    def run():
        try:
            answer["identity"] = asyncio.run(asyncio.wait_for(ask(), timeout))
        except BaseException as err:  # handed to the caller's thread
            answer["error"] = err

    thread = threading.Thread(target=run, name="visctrl-connect", daemon=True)
    thread.start()
    thread.join(timeout + 1.0)
    if "identity" in answer:
        return answer["identity"]
    raise answer.get("error") or TimeoutError()


def connect(address: str, *, timeout: float = CONNECT_TIMEOUT):
    """A Dask ``Client`` of the scheduler at ``address``, or a one-line error, within ``timeout``.

    The address is read first (a malformed one or an unknown scheme is
    refused without a connection); then the server there is asked what it is,
    on a private event loop; only a Dask scheduler that answers gets a client.
    A refusal leaves no thread or event loop running.

    Parameters
    ----------
    address : str
        The scheduler's address, such as ``tcp://HOST:8786``.
    timeout : float
        Seconds that reaching the scheduler may take in all.

    Returns
    -------
    dask.distributed.Client
        Not set as the default client; close it with :func:`close`.

    Raises
    ------
    ScenarioError
        Naming ``--scheduler``, if Dask distributed is not installed, the
        address is malformed, nothing answers there within ``timeout`` seconds
        or what answers is not a Dask scheduler; naming ``--connect-timeout``
        if ``timeout`` is not a finite number > 0.
    """
    check_seconds("--connect-timeout", timeout, error=UsageError)
    try:
        from dask.distributed import Client
    except ImportError:
        raise UsageError(
            "--scheduler: needs Dask distributed (pip install 'visctrl[dask]')"
        ) from None
    address = _checked_address(address)
    deadline = _time.monotonic() + timeout
    try:
        identity = _identity(address, timeout)
    except OSError as err:  # nothing there, or it never answered
        # Dask tries again until the timeout when nothing listens (a scheduler
        # may be starting): a time-out says all there is to say.
        timed_out = isinstance(err, TimeoutError) or str(err).startswith("Timed out")
        raise ClusterError(
            f"--scheduler: no Dask scheduler answered at {address!r} within "
            f"--connect-timeout {timeout:g} s" + ("" if timed_out else f" ({_one_line(err)})")
        ) from None
    except Exception as err:  # something else is there (a web server, say)
        raise ClusterError(
            f"--scheduler: {address!r} did not answer as a Dask scheduler ({_one_line(err)})"
        ) from None
    kind = identity.get("type") if isinstance(identity, dict) else None
    if kind != "Scheduler":
        what = f"a Dask {kind}" if kind else "not a Dask server"
        raise ClusterError(f"--scheduler: {address!r} is {what}, not a scheduler")
    failure = None
    try:
        return Client(address, timeout=max(deadline - _time.monotonic(), 0.5), set_as_default=False)
    except Exception as err:  # it went away since it answered
        failure = f"--scheduler: cannot connect to {address!r} ({_one_line(err)})"
    # Raised outside the handler, so that the half-made client is not kept alive
    # by the exception's context (it would stall the interpreter's exit).
    raise ClusterError(failure)


@contextlib.contextmanager
def local_cluster(
    n_workers: int = 2, *, processes: bool = True, timeout: float = LOCAL_TIMEOUT
) -> Iterator[Any]:
    """A Dask ``LocalCluster`` of one-thread workers, started and closed within ``timeout``.

    ``with LocalCluster(...)`` waits without end if a worker never starts or
    never stops; this one gives up.  Its web servers take no fixed port, so
    that two of them, or another program's, do not collide.

    Parameters
    ----------
    n_workers : int
        Workers, each one thread (0: none yet, ``cluster.scale(n)`` adds them).
    processes : bool
        Workers in processes of their own (as a sweep's are on a real
        cluster); ``False`` runs them as threads of this process.
    timeout : float
        Seconds that starting the cluster may take, and closing it.

    Yields
    ------
    dask.distributed.LocalCluster
        Give its ``scheduler_address`` to :func:`~visctrl.run_sweep` (or
        ``visctrl sweep --scheduler``).

    Raises
    ------
    UsageError
        If Dask distributed is not installed, ``n_workers`` is not a whole
        number ≥ 0 or ``timeout`` not a finite number > 0.
    ClusterError
        If the cluster did not start within ``timeout`` seconds, or failed to.

    Examples
    --------
    >>> with local_cluster(1, processes=False) as cluster:
    ...     client = connect(cluster.scheduler_address)
    ...     print(client.submit(pow, 3, 2).result(timeout=10))
    ...     close(client)
    9
    """
    check_seconds("timeout", timeout, error=UsageError)
    if isinstance(n_workers, bool) or not isinstance(n_workers, int) or n_workers < 0:
        raise UsageError(f"n_workers: expected a whole number >= 0, got {n_workers!r}")
    try:
        from dask import distributed
    except ImportError:
        raise UsageError(
            "local_cluster: needs Dask distributed (pip install 'visctrl[dask]')"
        ) from None
    made: dict = {}
    lock = threading.Lock()

    def start():
        try:
            cluster = distributed.LocalCluster(
                n_workers=n_workers,
                threads_per_worker=1,
                processes=processes,
                dashboard_address=None,
                scheduler_kwargs={"dashboard_address": ":0"},
                silence_logs=logging.ERROR,
                death_timeout=timeout,  # a worker's own start, bounded
            )
        except BaseException as err:  # handed to the caller's thread
            made["error"] = err
            return
        with lock:
            made["cluster"] = cluster
            late = made.get("abandoned", False)
        if late:  # the caller gave up waiting: nobody else will close it
            with contextlib.suppress(Exception):
                cluster.close(timeout=timeout)

    # Started in a thread of its own, so that a start that never ends holds
    # only that thread.
    thread = threading.Thread(target=start, name="visctrl-local-cluster", daemon=True)
    thread.start()
    thread.join(timeout)
    with lock:
        cluster = made.get("cluster")
        made["abandoned"] = cluster is None
    if cluster is None:
        why = made.get("error")
        what = f"failed to start ({_one_line(why)})" if why else f"not started within {timeout:g} s"
        raise ClusterError(f"local_cluster: {n_workers} Dask worker(s) {what}")
    try:
        yield cluster
    finally:
        with contextlib.suppress(Exception):  # a close that times out leaves it to the OS
            cluster.close(timeout=timeout)


def close(client, *, timeout: float = CLOSE_TIMEOUT) -> None:
    """Close ``client`` within ``timeout`` seconds, whatever became of its scheduler.

    Parameters
    ----------
    client : dask.distributed.Client
        The client.
    timeout : float
        Seconds to wait at most.
    """
    with contextlib.suppress(Exception):
        client.close(timeout=timeout)


# ----------------------------------------------------------------------------- running
@dataclass
class _Task:
    tag: Any
    args: tuple
    future: Any = None
    tries: int = 0
    stalled_since: float | None = None


class _Driver:
    """The tasks sent and not yet ended, and what the scheduler says of them."""

    def __init__(self, client, fn, on_done, *, retries, worker_timeout, name, note):
        self.client, self.fn, self.on_done = client, fn, on_done
        self.retries, self.worker_timeout = retries, worker_timeout
        self.name, self.note = name, note
        self.call_timeout = min(CALL_TIMEOUT, max(worker_timeout, 1.0))
        self.poll = min(POLL, worker_timeout / 4)
        self.pending: list[_Task] = []
        self.workers: dict = {}
        self.alone_since: float | None = None
        self.fetching = True

    # -- bounded calls
    def _call(self, method: str, **kwargs):
        """A scheduler handler's answer, or ``None`` if it gave none within the call timeout."""
        try:
            handler = getattr(self.client.scheduler, method)
            return self.client.sync(handler, callback_timeout=self.call_timeout, **kwargs)
        except Exception:  # no answer: the scheduler is busy, gone or being reconnected to
            return None

    def submit(self, task: _Task) -> None:
        if self.client.status == "closed":
            raise WorkerTimeout("--scheduler: the connection to the Dask scheduler was closed")
        where = self.where(task)
        task.tries += 1
        task.stalled_since = None
        task.future = self.client.submit(
            self.fn, *task.args, pure=False, retries=self.retries, **where
        )

    def where(self, task: _Task) -> dict:
        """Where ``task``'s next try may run (``client.submit``'s ``workers``): anywhere."""
        return {}

    def release(self) -> None:
        for task in self.pending:
            task.future.release()  # the scheduler forgets it (not a wait)
        self.pending.clear()

    def add(self, task: _Task) -> None:
        self.submit(task)
        self.pending.append(task)

    # -- one look at every task
    def wait(self) -> None:
        # Until a task ends or ``poll`` has passed (a stalled one is looked at
        # again only after a pause).  A future's status is the client's own
        # record, read without a call; Dask's ``wait(..., timeout=)`` instead
        # waits on the client's event loop with no bound of its own, and a
        # sweep was once found waiting there when its notebook cell timed out.
        futures = [t.future for t in self.pending if t.stalled_since is None]
        end = _time.monotonic() + self.poll
        while _time.monotonic() < end:
            if any(f.status != "pending" for f in futures):
                return
            _time.sleep(WAKE)

    def look(self) -> None:
        workers = self._call("ncores_running")
        states = None
        if workers:
            keys = [t.future.key for t in self.pending]
            states = self._call("get_task_status", keys=keys)
        self.fetching = True
        ended = 0
        for task in list(self.pending):
            ended += self._settle(task, bool(workers), states)
        now = _time.monotonic()
        if workers is not None:
            self.workers = workers
        if workers or ended:
            self.alone_since = None
        elif self.alone_since is None:
            self.alone_since = now
            self.note(f"no Dask worker; waiting up to {self.worker_timeout:g} s for one")
        elif now - self.alone_since > self.worker_timeout:
            silent = " (the scheduler did not answer)" if workers is None else ""
            raise WorkerTimeout(
                f"--worker-timeout: no Dask worker for {self.worker_timeout:g} s{silent}"
            )

    def _settle(self, task: _Task, workers: bool, states) -> int:
        """Hand on ``task`` if it ended, or watch it; 1 if it ended."""
        future = task.future
        status = future.status
        if status == "finished":
            if not self.fetching:  # one fetch failed in this look: the others wait for the next
                return 0
            try:
                value = future.result(timeout=self.call_timeout)
            except Exception:  # its result went with its worker: computed again, or stalled
                self.fetching = False
                return self._stalled(task, "its result could not be fetched", workers)
            return self._end(task, value, None)
        if status == "error":
            try:
                err = future.exception(timeout=self.call_timeout)
            except Exception as failure:
                err = failure
            return self._end(task, None, err)
        if status == "cancelled":  # the scheduler restarted, or was lost and found again
            self._again(task, "it was cancelled by the scheduler")
            return 0
        if not isinstance(states, dict):  # no word from the scheduler this time
            return 0
        # Pending or lost: on its way, or held where nothing computes it.
        state = states.get(future.key)
        if state in _ON_ITS_WAY:
            task.stalled_since = None
            return 0
        why = f"the scheduler held it as {state!r}" if state else "the scheduler did not know it"
        return self._stalled(task, why, workers)

    def _stalled(self, task: _Task, why: str, workers: bool) -> int:
        now = _time.monotonic()
        if not workers:  # the no-worker clock runs instead
            task.stalled_since = None
        elif task.stalled_since is None:
            task.stalled_since = now
        elif now - task.stalled_since >= self.worker_timeout:
            self._again(task, f"{why} for {self.worker_timeout:g} s")
        return 0

    def _again(self, task: _Task, why: str) -> None:
        """Submit ``task`` once more, or end it as failed after its last try."""
        task.future.release()
        tries = self.retries + 1
        if task.tries >= tries:
            self.pending.remove(task)
            err = TaskStalled(f"no live Dask worker computed it ({why}, on each of {tries} tries)")
            self.on_done(task.tag, None, err)
            return
        again = f"submitted again (try {task.tries + 1} of {tries})"
        self.note(f"{self.name(task.tag)}: {why}; {again}")
        self.submit(task)

    def _end(self, task: _Task, value, err) -> int:
        self.pending.remove(task)
        task.future.release()
        self.on_done(task.tag, value, err)
        return 1


def run_tasks(
    client,
    fn: Callable,
    tasks: Iterable[tuple[Any, tuple]],
    on_done: Callable[[Any, Any, BaseException | None], None],
    *,
    retries: int = 2,
    worker_timeout: float = WORKER_TIMEOUT,
    name: Callable[[Any], str] = repr,
    note: Callable[[str], None] = lambda text: None,
) -> None:
    """Run ``fn(*args)`` on a Dask cluster for each ``(tag, args)``, none waited for for ever.

    ``tasks`` is read as they are sent, a few per worker thread at a time.
    Each task ends in ``on_done(tag, value, None)``, called in this thread as
    it is fetched (in the order tasks end), or ``on_done(tag, None, error)``:
    the exception the task raised on its last try, Dask's ``KilledWorker`` if
    its worker died on every try, or :class:`TaskStalled` if no live worker
    computed it.  A task whose result went with its worker is computed again
    by the scheduler when a worker is there; one held where nothing computes
    it for ``worker_timeout`` seconds, or whose result cannot be fetched for
    that long, is submitted again, up to ``retries`` times.

    Parameters
    ----------
    client : dask.distributed.Client
        A client of the cluster (:func:`connect`).
    fn : callable
        Run on a worker as ``fn(*args)``; what it returns is ``value``.
    tasks : iterable of (tag, args)
        ``tag`` is handed back to ``on_done``, ``args`` to ``fn``.
    on_done : callable
        Called once for each task.  What it raises stops the run.
    retries : int
        Times a task that raised, or stalled, is run again.
    worker_timeout : float
        Seconds without a worker before :class:`WorkerTimeout`, and that a
        task may stall before it is submitted again.
    name : callable
        The name of a task in the lines given to ``note``, from its tag.
    note : callable
        Given a line to show when the run waits for a worker or submits a
        task again.

    Raises
    ------
    WorkerTimeout
        If no worker was there, or the scheduler did not answer, for
        ``worker_timeout`` seconds; the tasks not yet ended are released.

    Examples
    --------
    >>> squares = {}
    >>> with local_cluster(1, processes=False) as cluster:
    ...     client = connect(cluster.scheduler_address)
    ...     tasks = [(i, (i, 2)) for i in range(4)]
    ...     run_tasks(client, pow, tasks, lambda i, value, err: squares.update({i: value}))
    ...     close(client)
    >>> dict(sorted(squares.items()))
    {0: 0, 1: 1, 2: 4, 3: 9}
    """
    driver = _Driver(
        client,
        fn,
        on_done,
        retries=retries,
        worker_timeout=worker_timeout,
        name=name,
        note=note,
    )
    source = iter(tasks)
    exhausted = False
    driver.workers = driver._call("ncores_running") or {}
    try:
        while True:
            limit = max(4, 2 * sum(driver.workers.values()))
            while not exhausted and len(driver.pending) < limit:
                item = next(source, None)
                if item is None:
                    exhausted = True
                    break
                driver.add(_Task(*item))
            if not driver.pending:
                return
            driver.wait()
            driver.look()
    finally:
        driver.release()

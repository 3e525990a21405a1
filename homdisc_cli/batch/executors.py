"""Executors: run cases in this process, in local worker processes, or on Dask."""

from __future__ import annotations

import contextlib
from collections.abc import Sequence
from typing import Any

from ..core.text import one_line
from ..errors import HomdiscError
from .worker import EXIT_ERROR, _run_task, _worker_init


def _crash_row(case: dict[str, Any], stages: Sequence[str], exc: BaseException):
    row = {
        "name": case["name"], "dir": case["dir"], "source": case.get("source"),
        "params": case.get("params", {}), "status": "error", "exit_code": EXIT_ERROR,
        "stages": {st: {"status": "skipped"} for st in stages},
        "error": one_line(f"worker failed: {type(exc).__name__}: {exc}"),
        "wall_time_s": None,
    }
    return row, {}


#: seconds a worker may overrun ``--timeout`` (its own timer failed to stop it, e.g.
#: inside one long solver call) before it is killed and replaced
TIMEOUT_GRACE_S = 10.0
#: a worker process is assumed to need this much memory (for the ``--jobs`` cap)
WORKER_MEMORY_BYTES = 400 * 2**20


def job_count(requested: int | None, cases: int) -> int:
    """Worker processes to start: ``requested`` (default: all cores) capped by the cores,
    by half of the memory at :data:`WORKER_MEMORY_BYTES` each, and by the number of
    cases.

    Parameters
    ----------
    requested : int or None
        Worker processes asked for (None: all cores).
    cases : int
        Number of cases (no more workers than cases).
    """
    import os

    from ..spec.budget import _physical_memory

    cores = os.cpu_count() or 1
    by_memory = max(1, int(0.5 * _physical_memory() // WORKER_MEMORY_BYTES))
    want = cores if requested is None else int(requested)
    return max(1, min(want, cores, by_memory, max(cases, 1)))


def _die_with_parent(parent_pid: int) -> None:
    """Make this worker exit when the batch process dies (even by SIGKILL)."""
    import os
    import sys
    import threading
    import time

    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(1, int(signal.SIGKILL), 0, 0, 0)  # PR_SET_PDEATHSIG
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent_pid:
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(1.0)
            if os.getppid() != parent_pid:
                os._exit(1)

    threading.Thread(target=watch, daemon=True).start()


def _worker_main(conn: Any, parent_pid: int) -> None:
    """A local worker process: run the cases sent on ``conn`` until told to stop."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the batch process stops us
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    _die_with_parent(parent_pid)
    _worker_init()
    while True:
        try:
            task = conn.recv()
        except (EOFError, OSError):
            return
        if task is None:
            return
        try:
            res = _run_task(task)
        except BaseException as e:  # noqa: BLE001 - reported as the case's error
            res = _crash_row(task[0], task[1], e)
        try:
            conn.send(res)
        except (OSError, EOFError):
            return


def _stop(workers: list[dict[str, Any]]) -> None:
    """Stop every worker within about a second (terminate, then kill)."""
    import time

    for w in workers:
        with contextlib.suppress(OSError, ValueError):
            w["conn"].close()
        if w["p"].is_alive():
            w["p"].terminate()
    deadline = time.monotonic() + 1.0
    for w in workers:
        w["p"].join(max(0.0, deadline - time.monotonic()))
        if w["p"].is_alive():
            w["p"].kill()
            w["p"].join(1.0)


def _run_local(cases, stages, options, jobs, on_done):
    """Run the cases in ``jobs`` worker processes (in this process when ``jobs`` is 1 and
    there is no timeout; with a timeout always in workers, so that a stopped case cannot
    leave this process in a half-done state):
    per-case ``options["timeout"]`` (a worker that overruns it by
    :data:`TIMEOUT_GRACE_S` is killed and replaced), a worker that dies is that case's
    error, the workers die with this process, and on an interrupt they are stopped
    within seconds."""
    limit = getattr(options, "timeout", None)
    if (jobs <= 1 or len(cases) <= 1) and not limit:
        for c in cases:
            on_done(c, *_run_task((c, list(stages), options)))
        return
    import multiprocessing
    import multiprocessing.connection
    import os
    import time
    from collections import deque

    from .worker import timeout_row

    ctx = multiprocessing.get_context("spawn")
    queue = deque(cases)
    workers: list[dict[str, Any]] = []

    def start() -> dict[str, Any]:
        a, b = ctx.Pipe()
        p = ctx.Process(target=_worker_main, args=(b, os.getpid()), daemon=True)
        p.start()
        b.close()
        return {"p": p, "conn": a, "case": None, "t0": 0.0}

    def assign(w: dict[str, Any]) -> None:
        if queue:
            c = queue.popleft()
            w["case"], w["t0"] = c, time.monotonic()
            w["conn"].send((c, list(stages), options))

    try:
        for _ in range(min(jobs, len(cases))):
            workers.append(start())
        for w in workers:
            assign(w)
        while any(w["case"] is not None for w in workers):
            busy = [w for w in workers if w["case"] is not None]
            multiprocessing.connection.wait(
                [w["conn"] for w in busy] + [w["p"].sentinel for w in busy], timeout=0.5)
            for i, w in enumerate(workers):
                c = w["case"]
                if c is None:
                    continue
                res, replace = None, False
                try:
                    if w["conn"].poll():
                        res = w["conn"].recv()
                except (EOFError, OSError) as e:
                    res, replace = _crash_row(c, stages, e), True
                if res is None and not w["p"].is_alive():
                    res = _crash_row(c, stages, RuntimeError(
                        f"worker process died (exit code {w['p'].exitcode})"))
                    replace = True
                elapsed = time.monotonic() - w["t0"]
                if res is None and limit and elapsed > float(limit) + TIMEOUT_GRACE_S:
                    res, replace = (timeout_row(c, stages, float(limit), elapsed), {}), True
                if res is None:
                    continue
                if isinstance(res, tuple) and res and res[0].get("timed_out"):
                    replace = True  # stopped mid-computation: start from a clean process
                w["case"] = None
                if replace:
                    _stop([w])
                    if queue:
                        workers[i] = w = start()
                on_done(c, *res)
                assign(w)
    finally:
        for w in workers:
            with contextlib.suppress(OSError, ValueError):
                if w["p"].is_alive() and w["case"] is None:
                    w["conn"].send(None)
        _stop(workers)


#: seconds to wait for a Dask scheduler's handshake
SCHEDULER_DEADLINE_S = 10.0


def _probe_scheduler(address: str, deadline: float) -> None:
    """Check that something at ``address`` speaks Dask's protocol before connecting: it
    must accept the connection and send its handshake (a length-prefixed frame) within
    ``deadline`` seconds. A web server, a silent port or a closed one is refused here
    (distributed itself would read a web page's first bytes as a frame length and try to
    allocate exabytes, or wait forever)."""
    import socket
    import struct
    from urllib.parse import urlparse

    u = urlparse(address if "://" in address else f"tcp://{address}")
    if u.scheme not in ("tcp", "tls"):
        return  # other transports (inproc, ucx): left to distributed
    try:
        host, port = u.hostname, u.port
    except ValueError:
        host, port = None, None
    if not host or not port:
        raise HomdiscError(f"--scheduler {address}: expected tcp://HOST:PORT")
    import time

    end = time.monotonic() + deadline  # one deadline for the whole exchange, not per read

    def read(sk: Any, count: int) -> bytes:
        got = b""
        while len(got) < count:
            left = end - time.monotonic()
            if left <= 0:
                raise TimeoutError
            sk.settimeout(left)
            chunk = sk.recv(min(count - len(got), 1 << 16))
            if not chunk:
                raise HomdiscError(f"--scheduler {address}: the server closed the "
                                   "connection without a Dask handshake")
            got += chunk
        return got

    try:
        with socket.create_connection((host, port), timeout=deadline) as sk:
            if u.scheme == "tls":
                return
            head = read(sk, 8)
            (nbytes,) = struct.unpack("<Q", head)
            if not 0 < nbytes <= 2**26:
                raise HomdiscError(f"--scheduler {address}: the server does not speak "
                                   "Dask's protocol (not a Dask scheduler?)")
            read(sk, nbytes)  # the whole handshake message, within the same deadline
    except TimeoutError:
        raise HomdiscError(f"--scheduler {address}: no complete Dask handshake within "
                           f"{deadline:g} s (is it a Dask scheduler?)") from None
    except OSError as e:
        raise HomdiscError(f"--scheduler {address}: cannot connect: "
                           f"{one_line(e.strerror or e)}") from None


def _dask_client(scheduler: str, deadline: float = SCHEDULER_DEADLINE_S):
    """A ``distributed.Client`` connected to ``scheduler`` (HomdiscError if Dask is missing
    or the scheduler cannot be reached or does not answer within ``deadline``)."""
    try:
        from distributed import Client
    except ImportError:
        raise HomdiscError(
            "--scheduler needs Dask: install the optional extra, pip install 'homdisc[dask]'"
        ) from None
    _probe_scheduler(scheduler, deadline)
    import threading

    box: dict[str, Any] = {}

    def connect() -> None:
        try:
            box["client"] = Client(scheduler, timeout=f"{deadline:g}s")
        except BaseException as e:  # noqa: BLE001 - reported below
            box["error"] = e

    th = threading.Thread(target=connect, daemon=True)
    th.start()
    th.join(deadline + 5.0)
    if "client" in box:
        return box["client"]
    e = box.get("error")
    if e is None:
        raise HomdiscError(f"--scheduler {scheduler}: no answer within {deadline:g} s")
    raise HomdiscError(f"--scheduler {scheduler}: cannot connect: "
                       f"{one_line(f'{type(e).__name__}: {e}')}") from None


#: seconds the cluster may have no worker at all (all died, the scheduler is gone)
#: before the cases still waiting become errors and the batch ends
NO_WORKER_GRACE_S = 30.0


def _worker_count(client) -> int:
    try:
        return len(client.scheduler_info().get("workers", {}))
    except Exception:  # the scheduler is gone or does not answer: no worker either
        return 0


def _run_dask(cases, stages, options, client, on_done):
    import time

    from distributed import wait

    try:
        futs = client.map(_run_task, [(c, list(stages), options) for c in cases], pure=False)
        by_key = {f.key: c for f, c in zip(futs, cases, strict=True)}
        pending = set(futs)
        lonely_since: float | None = None
        while pending:
            try:
                done, pending = wait(pending, timeout=1.0, return_when="FIRST_COMPLETED")
            except TimeoutError:
                done = set()
            for fut in done:
                c = by_key[fut.key]
                try:
                    row, files = fut.result()
                except Exception as e:
                    row, files = _crash_row(c, stages, e)
                on_done(c, row, files)
            if not pending:
                break
            if _worker_count(client):
                lonely_since = None
            elif lonely_since is None:
                lonely_since = time.monotonic()
            elif time.monotonic() - lonely_since > NO_WORKER_GRACE_S:
                why = HomdiscError(f"no Dask worker left for {NO_WORKER_GRACE_S:g} s (the "
                                   "workers died or the scheduler is gone)")
                for fut in sorted(pending, key=lambda f: str(f.key)):
                    c = by_key[fut.key]
                    fut.cancel()
                    on_done(c, *_crash_row(c, stages, why))
                break
    finally:
        client.close()

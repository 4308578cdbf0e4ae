"""Where a campaign's trials run: the backends behind ``swarmpc campaign --backend``.

A backend is a function ``open(workers, scheduler) -> context manager`` that yields a
:class:`Pool`: a :class:`concurrent.futures.Executor` (or ``None``: run the trials one after the
other in this process) and a description for campaign.json. The campaign's submit / wait loop
(:func:`swarmpc.campaign.runner.run_trials`) is the same for every backend; adding one is one
entry in :data:`BACKENDS`.

- ``local`` (default): ``workers`` processes forked from this one after the simulator is imported
  (a :class:`~concurrent.futures.ProcessPoolExecutor`), or this process alone for one worker. A
  worker ends when this process dies, however it dies (a killed campaign leaves no process behind).
- ``dask``: ``dask.distributed``'s executor (``client.get_executor(pure=False)``: every trial runs,
  even two with the same arguments). With ``scheduler`` (``tcp://host:8786``) it connects to a
  running cluster (SLURM through dask-jobqueue, Kubernetes through dask-kubernetes, or
  ``dask scheduler`` + ``dask worker`` by hand) and uses the workers it has; without, it starts a
  LocalCluster of ``workers`` single-threaded worker processes that listens on 127.0.0.1 only
  (dashboard included, on a free port) and stops it at the end. Needs the optional extra
  ``swarmpc[dask]``. Before the first trial it checks that every worker runs the same swarmpc
  source as this process (:func:`swarmpc.campaign.store.code_fingerprint`).

:func:`check_backend` validates a choice without starting anything; :class:`BackendError` is a
bad choice (the command line turns it into exit code 2).
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
import time
from collections.abc import Callable, Iterator
from concurrent.futures import Executor
from dataclasses import dataclass, field

CONNECT_TIMEOUT_S = 10.0  # waiting for a scheduler given by address
_ADDRESS = re.compile(r"^(tcp|tls)://[A-Za-z0-9_.\-\[\]:]+:\d{1,5}$")


class BackendError(Exception):
    """A backend that cannot be used as asked (bad name, bad address, missing extra, no answer)."""


@dataclass
class Pool:
    """An open backend: ``executor`` None means run in this process, one trial after the other."""

    executor: Executor | None
    info: dict = field(default_factory=dict)


def _end_with_parent(parent: int) -> None:
    """In a pool worker: exit when the campaign's process dies (even by SIGKILL), not linger idle."""
    import signal
    import sys

    if sys.platform.startswith("linux"):
        import ctypes

        ctypes.CDLL(None, use_errno=True).prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    else:
        import threading

        def watch() -> None:
            while os.getppid() == parent:
                time.sleep(0.5)
            os._exit(1)

        threading.Thread(target=watch, daemon=True).start()
    if os.getppid() != parent:  # died before the signal was asked for
        os._exit(1)


@contextlib.contextmanager
def open_local(workers: int, scheduler: str | None = None) -> Iterator[Pool]:
    if scheduler is not None:
        raise BackendError("--scheduler: only with --backend dask")
    if workers <= 1:
        yield Pool(None, {"backend": "local", "workers": 1})
        return
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor

    from .. import simulation  # noqa: F401  (imported before forking: every worker runs this code)

    pool = ProcessPoolExecutor(max_workers=workers, mp_context=multiprocessing.get_context("fork"),
                               initializer=_end_with_parent, initargs=(os.getpid(),))
    try:
        yield Pool(pool, {"backend": "local", "workers": workers})
    except BaseException:
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    else:
        pool.shutdown(wait=True)


def _import_distributed():
    try:
        import distributed
    except ImportError:
        raise BackendError("--backend dask: dask.distributed is not installed; "
                           "install the extra: pip install 'swarmpc[dask]'") from None
    return distributed


def _probe(address: str) -> None:
    """Fail at once when nothing listens at ``address`` (a Dask client would retry until its timeout)."""
    import socket

    host, _, port = address.split("://", 1)[1].rpartition(":")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=CONNECT_TIMEOUT_S).close()
    except OSError as exc:
        reason = "connection refused" if isinstance(exc, ConnectionRefusedError) else (exc.strerror or type(exc).__name__)
        raise BackendError(f"--scheduler {address}: no Dask scheduler reached ({reason})") from None


@contextlib.contextmanager
def open_dask(workers: int, scheduler: str | None = None) -> Iterator[Pool]:
    distributed = _import_distributed()

    with contextlib.ExitStack() as stack:
        if scheduler is None:
            import shutil
            import tempfile

            scratch = tempfile.mkdtemp(prefix="swarmpc-dask-")  # the workers' scratch, removed at the end
            stack.callback(shutil.rmtree, scratch, ignore_errors=True)
            import dask

            stack.enter_context(dask.config.set({"temporary-directory": scratch}))  # the scheduler's too
            cluster = stack.enter_context(distributed.LocalCluster(
                n_workers=workers, threads_per_worker=1, processes=True, host="127.0.0.1",
                dashboard_address="127.0.0.1:0", silence_logs=logging.ERROR, local_directory=scratch,
                preload=["swarmpc.simulation"]))  # each worker imports the simulator as it starts
            client = stack.enter_context(distributed.Client(cluster))
        else:
            from .store import code_fingerprint

            _probe(scheduler)
            try:
                client = stack.enter_context(distributed.Client(scheduler, timeout=f"{CONNECT_TIMEOUT_S}s"))
            except (OSError, TimeoutError) as exc:
                raise BackendError(f"--scheduler {scheduler}: no Dask scheduler answered within "
                                   f"{CONNECT_TIMEOUT_S:.0f} s ({type(exc).__name__})") from None
            try:
                theirs = client.run(code_fingerprint)  # {worker address: fingerprint}, workers there now
            except Exception as exc:  # noqa: BLE001  (e.g. a worker without swarmpc installed)
                raise BackendError(f"--scheduler {scheduler}: a worker cannot run swarmpc "
                                   f"({type(exc).__name__}: {' '.join(str(exc).split())[:200]})") from None
            other = sorted(w for w, sha in theirs.items() if sha != code_fingerprint())
            if other:
                raise BackendError(f"--scheduler {scheduler}: worker {other[0]} runs other swarmpc code "
                                   f"({len(other)} of {len(theirs)} workers); install the same version everywhere")
            workers = len(theirs)
        info = {"backend": "dask", "scheduler": scheduler or "LocalCluster on 127.0.0.1", "workers": workers}
        executor = client.get_executor(pure=False)
        try:
            yield Pool(executor, info)
        finally:  # closing the client (and the LocalCluster) drops what is still queued or running
            executor.shutdown(wait=False)


#: name -> ``open(workers, scheduler)``; the one place to add a backend.
BACKENDS: dict[str, Callable[[int, str | None], contextlib.AbstractContextManager[Pool]]] = {
    "local": open_local,
    "dask": open_dask,
}


def check_backend(name: str, scheduler: str | None) -> None:
    """Raise :class:`BackendError` for a choice that cannot work, before anything starts."""
    if name not in BACKENDS:
        raise BackendError(f"--backend {name!r}: expected one of {', '.join(BACKENDS)}")
    if scheduler is not None:
        if name != "dask":
            raise BackendError("--scheduler: only with --backend dask")
        if not _ADDRESS.match(scheduler):
            raise BackendError(f"--scheduler {scheduler!r}: expected a scheduler address such as tcp://host:8786")
    if name == "dask":
        _import_distributed()


def open_backend(name: str, workers: int = 1, scheduler: str | None = None):
    """The context manager of backend ``name`` (checked by :func:`check_backend`)."""
    check_backend(name, scheduler)
    return BACKENDS[name](workers, scheduler)

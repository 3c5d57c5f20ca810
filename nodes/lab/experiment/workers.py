"""Worker processes for runs that hold the GIL: a composed run (its nodes in one thread) gains
nothing from a second thread, so ``execute`` with more than one worker hands each composed
run to a worker process of its own.

A ``WorkerProcesses`` starts up to ``size`` Python processes (``python -m`` this module: a
fresh interpreter, never a ``fork``, which would copy Zenoh's and the parent's threads half-way)
as they are first needed and reuses an idle one for the next run, so a worker imports MuJoCo
and the nodes once. Jobs and replies are pickles on two pipes of its own.
``call(fn, args, started)`` runs ``fn(*args)`` in one of them and returns its result, or
raises ``RunError`` with the text ``"<ExceptionType>: <message>"`` of the exception the run
raised there (as ``execute`` words an in-process failure), or the way the worker died. The
caller's thread only waits; progress, retries and reports stay in the parent.

Each worker leads its own session, so a terminal's Ctrl-C reaches only the parent, which
stops the worker by its pid (``started`` is handed a ``Stoppable`` for that); ``close``
ends every worker ever started (by pid), and a worker whose parent has gone exits by itself.
"""
from __future__ import annotations

import contextlib
import os
import pickle
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from typing import IO, Any

from musclenet.protocol.runtime.children import child_env, describe_returncode

#: s a worker gets to leave by itself when ``close`` asks it to (then it is killed)
CLOSE_GRACE_S = 5.0
#: s between a worker's checks that its parent is still there
PARENT_CHECK_S = 1.0


class RunError(Exception):
    """A run that failed in a worker process; ``text`` is ``"<ExceptionType>: <message>"``."""

    def __init__(self, text: str) -> None:
        super().__init__(text)
        self.text = text


class _Worker:
    """One worker process and the pipes to it (``to``: jobs, ``back``: replies)."""

    def __init__(self) -> None:
        job_r, job_w = os.pipe()
        reply_r, reply_w = os.pipe()
        try:
            self.proc = subprocess.Popen(
                [sys.executable, "-m", __name__, str(job_r), str(reply_w), str(os.getpid())],
                pass_fds=(job_r, reply_w), stdin=subprocess.DEVNULL, env=child_env(),
                start_new_session=True)
        except BaseException:  # no worker: our ends of its pipes are nobody's to close later
            os.close(job_w)
            os.close(reply_r)
            raise
        finally:  # the worker's ends: held here too, a dead worker would never read as EOF
            os.close(job_r)
            os.close(reply_w)
        self.to: IO[bytes] = os.fdopen(job_w, "wb")
        self.back: IO[bytes] = os.fdopen(reply_r, "rb")
        self.closed = False

    def send(self, data: bytes) -> None:
        self.to.write(data)
        self.to.flush()

    def recv(self) -> Any:
        return pickle.load(self.back)

    def close(self) -> None:
        self.closed = True
        for f in (self.to, self.back):
            with contextlib.suppress(OSError):
                f.close()


class _Handle:
    """The ``Stoppable`` of a run under way in a worker: ``stop`` kills the worker by pid."""

    def __init__(self, worker: _Worker) -> None:
        self.worker = worker
        self.reason = ""

    def stop(self, reason: str) -> None:
        self.reason = reason
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.worker.proc.pid, signal.SIGKILL)


class WorkerProcesses:
    """Up to ``size`` worker processes, started when first needed (see the module doc)."""

    def __init__(self, size: int) -> None:
        if size < 1:
            raise ValueError(f"size must be at least 1, got {size}")
        self.size = size
        self._lock = threading.Lock()
        self._idle: list[_Worker] = []
        self._all: list[_Worker] = []
        self._closed = False

    @property
    def pids(self) -> list[int]:
        """The pids of every worker started so far (alive, or gone and reaped)."""
        with self._lock:
            return [w.proc.pid for w in self._all]

    def call(self, fn: Callable[..., Any], args: tuple[Any, ...],
             started: Callable[[Any], None] | None = None) -> Any:
        """``fn(*args)`` in a worker (``fn`` and ``args`` must pickle: data and module-level
        callables, not closures: else the pickling error, before any worker is taken);
        ``started`` gets the run's ``Stoppable`` before it runs."""
        job = pickle.dumps((fn, args))
        worker = self._take()
        handle = _Handle(worker)
        if started is not None:
            try:
                started(handle)
            except BaseException:  # the worker did nothing yet: back to the pool
                self._give(worker)
                raise
        try:
            worker.send(job)
            kind, value = worker.recv()
        except (EOFError, OSError, pickle.UnpicklingError) as exc:  # the worker died, or was stopped
            with contextlib.suppress(subprocess.TimeoutExpired):
                worker.proc.wait(CLOSE_GRACE_S)
            worker.close()
            if handle.reason:
                raise RunError(f"RuntimeError: stopped ({handle.reason})") from None
            code = worker.proc.returncode
            how = describe_returncode(code) if code is not None else f"lost its pipe ({exc})"
            raise RunError(f"RuntimeError: the worker process (pid {worker.proc.pid}) {how} during the "
                           "run") from None
        self._give(worker)
        if kind == "error":
            raise RunError(value)
        return value

    def close(self, kill: bool = False) -> None:
        """End every worker: asked to leave (``kill``: killed at once), killed by pid after
        ``CLOSE_GRACE_S``; waits until each has gone."""
        with self._lock:
            self._closed = True
            workers = list(self._all)
            self._idle.clear()
        for w in workers:
            if not kill and not w.closed:
                with contextlib.suppress(OSError):
                    w.send(pickle.dumps(None))
            w.close()  # EOF on its job pipe: an idle worker leaves
        deadline = time.monotonic() + (0.0 if kill else CLOSE_GRACE_S)
        for w in workers:
            try:
                w.proc.wait(max(0.0, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(w.proc.pid, signal.SIGKILL)
                w.proc.wait()

    def _take(self) -> _Worker:
        with self._lock:
            if self._closed:
                raise RunError("RuntimeError: the worker processes are closed")
            while self._idle:
                worker = self._idle.pop()
                if worker.proc.poll() is None:
                    return worker
                worker.close()  # died while idle: not reused
            if sum(not w.closed for w in self._all) >= self.size:  # execute runs at most size at once
                raise RunError(f"RuntimeError: more than {self.size} runs at once")
            worker = _Worker()
            self._all.append(worker)
            return worker

    def _give(self, worker: _Worker) -> None:
        with self._lock:
            if not self._closed:
                self._idle.append(worker)


def _serve(jobs: IO[bytes], replies: IO[bytes], parent: int) -> None:
    """A worker's life: each job (fn, args) in turn until told to go (None, or the parent's
    end closed), or until the parent has gone."""
    threading.Thread(target=_exit_with_parent, args=(parent,), daemon=True, name="parent-watch").start()
    while True:
        try:
            job = pickle.load(jobs)
        except (EOFError, OSError):
            return
        if job is None:
            return
        fn, args = job
        try:
            reply: tuple[str, Any] = ("ok", fn(*args))
        except Exception as exc:  # the run's failure goes back as execute words it in-process
            reply = ("error", f"{type(exc).__name__}: {exc}")
        try:
            data = pickle.dumps(reply)
        except Exception as exc:  # the result does not pickle: say so rather than vanish
            data = pickle.dumps(("error", f"RuntimeError: the run's result could not be sent back ({exc})"))
        try:
            replies.write(data)
            replies.flush()
        except OSError:
            return  # the parent has gone


def _exit_with_parent(parent: int) -> None:
    """End this worker at once when its parent has gone (it would be re-parented)."""
    while os.getppid() == parent:
        time.sleep(PARENT_CHECK_S)
    os._exit(1)


if __name__ == "__main__":  # python -m ...workers JOB_FD REPLY_FD PARENT_PID (started by _Worker)
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # stopped by the parent, by pid
    _serve(os.fdopen(int(sys.argv[1]), "rb"), os.fdopen(int(sys.argv[2]), "wb"), int(sys.argv[3]))

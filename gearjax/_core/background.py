"""Background threads that never break the program's exit.

XLA aborts the whole process (SIGABRT: ``terminate called after throwing an instance of
''``, ``FATAL: exception not rethrown``) when the interpreter is finalised while a thread is
inside a compilation: finalisation kills daemon threads, and the forced unwind crosses
XLA's C++ frames. So every background thread of gearjax (the tangent program compiled
ahead of need, the demo's fit) is started by `start` and registered here, and an
``atexit`` handler (which runs while daemon threads still run, before the interpreter is
torn down) waits for the live ones: a compilation ends within seconds, and a successful
run exits with 0. A Ctrl-C during that wait, or `exit_now` (the command line, which must
end at once on an error or Ctrl-C), ends the process with ``os._exit`` after flushing the
standard streams: nothing is finalised, so nothing aborts, and the exit status is the one
asked for.
"""

from __future__ import annotations

import atexit
import os
import sys
import threading

_live: set[threading.Thread] = set()
_lock = threading.Lock()


def start(fn, name: str, low_priority: bool = False) -> threading.Thread:
    """Run ``fn()`` in a registered daemon thread (its errors are ``fn``'s to handle); with
    ``low_priority`` the thread runs at the lowest scheduling priority (Linux: a nice value
    per thread), so work done ahead of need takes only idle cores."""

    def work():
        try:
            if low_priority:
                _lower_priority()
            fn()
        finally:
            with _lock:
                _live.discard(threading.current_thread())

    thread = threading.Thread(target=work, name=name, daemon=True)
    with _lock:
        _live.add(thread)
    # registered again at every start so that it runs before any exit handler registered
    # since (atexit runs last-in first-out; JAX registers some of its own lazily)
    atexit.unregister(_wait_at_exit)
    atexit.register(_wait_at_exit)
    thread.start()
    return thread


def _lower_priority():
    try:
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), 19)
    except (AttributeError, OSError):  # not Linux, or not allowed: normal priority
        pass


def running() -> list[threading.Thread]:
    """The registered threads still running."""
    with _lock:
        return [t for t in _live if t.is_alive()]


def _flush():
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except Exception:  # noqa: BLE001 (a closed stream: nothing to flush)
            pass


def exit_now(code: int) -> None:
    """End the process with ``code`` now if a registered thread still runs (flushing the
    standard streams first); otherwise return and let the caller exit normally."""
    if running():
        _flush()
        os._exit(code)


def _wait_at_exit():
    try:
        for thread in running():
            thread.join()
    except KeyboardInterrupt:
        _flush()
        os._exit(130)

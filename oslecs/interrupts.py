"""SIGINT, SIGTERM and SIGHUP end a run at the next frame, the same way, leaving nothing behind.

An exception raised by a signal handler lands in whatever Python code runs at that moment: in the
middle of a ctypes call into GL it comes out as a ``ctypes.ArgumentError``, and some libraries
catch and drop it. So while a run renders (:func:`deferred`), a signal is only noted, and the
run raises :class:`Interrupted` at the next safe point (:func:`check`, once a frame); its
``with`` blocks then remove their temporaries. A second signal while one is pending raises at
once (a user who insists). Outside a run, SIGTERM and SIGHUP raise :class:`Interrupted` at once
(:func:`install`), as Ctrl-C raises KeyboardInterrupt.
"""

from __future__ import annotations

import signal
import threading
from contextlib import contextmanager

__all__ = ["Interrupted", "check", "deferred", "forget", "install", "pending"]

SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP") if hasattr(signal, name))

_pending: int | None = None
_deferring = 0


class Interrupted(KeyboardInterrupt):
    """The run was stopped by a signal (``signum``); a KeyboardInterrupt, so code that handles
    Ctrl-C handles it."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = int(signum)


def _handler(signum, frame):
    global _pending
    if _deferring and _pending is None:
        _pending = signum
        return
    _pending = signum
    raise Interrupted(signum)


def pending() -> int | None:
    """The signal received and not yet acted on, or None."""
    return _pending


def check() -> None:
    """Raise :class:`Interrupted` if a signal came since the last check."""
    global _pending
    if _pending is not None:
        signum, _pending = _pending, None
        raise Interrupted(signum)


def _in_main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextmanager
def install(signals=SIGNALS[1:]):
    """``signals`` (default SIGTERM and SIGHUP) raise :class:`Interrupted` inside the block;
    the previous handlers come back after it. Nothing happens outside the main thread."""
    with _handling(signals, defer=False):
        yield


@contextmanager
def deferred():
    """Inside the block, SIGINT, SIGTERM and SIGHUP are noted for :func:`check` instead of
    raising wherever the code is (see the module's note); one still pending at the end of the
    block is raised there."""
    with _handling(SIGNALS, defer=True):
        yield
        check()


def forget() -> None:
    """Drop a pending signal (one that came while the output was being finished: the run is done)."""
    global _pending
    _pending = None


@contextmanager
def _handling(signals, defer: bool):
    global _deferring, _pending
    if not _in_main_thread():
        yield
        return
    previous = {s: signal.signal(s, _handler) for s in signals}
    _deferring += defer
    try:
        yield
    except Interrupted:
        _pending = None
        raise
    except BaseException as e:  # a signal's exception that a library wrapped in one of its own
        if _pending is None:
            raise
        signum, _pending = _pending, None
        raise Interrupted(signum) from e
    finally:
        _deferring -= defer
        if not defer:
            _pending = None  # (one that a library swallowed: it must not stop the next command)
        for s, h in previous.items():
            signal.signal(s, h)

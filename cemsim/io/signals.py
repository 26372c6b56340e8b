"""SIGINT and SIGTERM as exceptions, so that an interrupted run cleans up and says so.

The command line runs inside :func:`raise_on_signals`: either signal raises :class:`~cemsim.errors.Interrupted`
(a ``KeyboardInterrupt``) where the program is, so that ``finally`` blocks remove temporary files
(:mod:`cemsim.io.atomic`) and the command ends with one line and exit status 130 or 143.

exudyn's solver swallows Ctrl-C (it stops and returns, or turns the exception into its own error): code that calls
it wraps the call in :func:`watching` and asks :meth:`Watch.check` afterwards, which re-raises the interrupt.
:func:`deferred` holds both signals back over a few lines that must not be cut (moving finished files into place).
"""

from __future__ import annotations

import contextlib
import signal
import threading

from cemsim.errors import Interrupted

__all__ = ["Watch", "deferred", "raise_on_signals", "watching"]

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_state = {"count": 0, "last": None}


def _handler(signum, frame):
    _state["count"] += 1
    _state["last"] = signum
    raise Interrupted(signum)


def _main_thread():
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def raise_on_signals(signums=SIGNALS):
    """Within the block SIGINT and SIGTERM raise :class:`~cemsim.errors.Interrupted` (main thread only; elsewhere
    nothing changes). The previous handlers are restored on exit."""
    previous = {}
    if _main_thread():
        for s in signums:
            previous[s] = signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, h in previous.items():
            signal.signal(s, h)


class Watch:
    """What :func:`watching` yields: :meth:`check` raises the interrupt a library swallowed."""

    def __init__(self):
        self.start = _state["count"]

    @property
    def interrupted(self):
        """The :class:`~cemsim.errors.Interrupted` of a signal received within the block, or None."""
        if _state["count"] > self.start:
            return Interrupted(_state["last"])
        return None

    def check(self):
        """Raise the interrupt received within the block, if any."""
        exc = self.interrupted
        if exc is not None:
            raise exc from None


@contextlib.contextmanager
def watching():
    """Record SIGINT received within the block (installing the raising handler when Python's default one is in
    place), so that a library that swallows the ``KeyboardInterrupt`` cannot hide it: see :meth:`Watch.check`."""
    previous = None
    if _main_thread() and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        previous = signal.signal(signal.SIGINT, _handler)
    try:
        yield Watch()
    finally:
        if previous is not None:
            signal.signal(signal.SIGINT, previous)


@contextlib.contextmanager
def deferred(signums=SIGNALS):
    """Hold SIGINT and SIGTERM back within the block (they are delivered at its end): for a few lines that must
    not be cut half way, such as moving a set of finished files into place."""
    if not (_main_thread() and hasattr(signal, "pthread_sigmask")):
        yield
        return
    old = signal.pthread_sigmask(signal.SIG_BLOCK, set(signums))
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)

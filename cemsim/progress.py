"""Progress of long runs on stderr (tqdm), never on stdout (which carries the tables and ``--json``).

One rule for every bar cemsim draws (:func:`progress_enabled`): a bar is drawn when the caller wants one (not with
``--json``, not when a library caller passes ``progress=False``) and stderr is a terminal. Off a terminal (a log
file, a pipe, CI, the captured output of a test) tqdm's carriage-return updates are noise, not information, so
nothing is written; ``CEMSIM_PROGRESS=1`` draws the bars anyway (e.g. into a log that is followed with
``tail -f``), ``CEMSIM_PROGRESS=0`` never draws them.

:func:`progress_bar` is a tqdm bar with a total; :class:`Steps` counts the named steps of a command (building the
model, solving the modes, the banded MSE, ...), each shown as it runs.

>>> with Steps("demo", ["model", "modes"], enabled=False) as steps:
...     steps.advance()
...     steps.advance()
>>> steps.done
2
"""

from __future__ import annotations

import os
import sys

__all__ = ["ENV", "Steps", "progress_bar", "progress_enabled"]

#: Environment variable: 1 (or yes/on/always) draws the bars off a terminal too, 0 (no/off/never) never draws them
ENV = "CEMSIM_PROGRESS"
_ALWAYS = {"1", "yes", "on", "always", "true"}
_NEVER = {"0", "no", "off", "never", "false"}


def progress_enabled(enabled=True, stream=None):
    """Whether a bar is drawn: never when ``enabled`` is False; else as :data:`ENV` says, and when it is unset (or
    says anything else) when ``stream`` (default stderr) is a terminal."""
    if not enabled:
        return False
    setting = os.environ.get(ENV, "").strip().lower()
    if setting in _ALWAYS:
        return True
    if setting in _NEVER:
        return False
    stream = sys.stderr if stream is None else stream
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):  # no isatty, or a closed stream
        return False


def progress_bar(total, desc, unit="step", enabled=True, **options):
    """A tqdm bar on stderr with ``total`` (drawn as :func:`progress_enabled` says); ``options`` go to tqdm
    (``initial`` ...)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr,
                disable=not progress_enabled(enabled), **options)


class Steps:
    """Named steps of a command as a bar with their number as total; :meth:`advance` when one is done."""

    def __init__(self, desc, names, enabled=True):
        self.names = list(names)
        self.done = 0
        self.bar = progress_bar(len(self.names), desc, "step", enabled)
        if self.names:
            self.bar.set_postfix_str(self.names[0])

    def advance(self):
        """One step done (the bar closes itself after the last)."""
        self.done += 1
        self.bar.update(1)
        if self.done < len(self.names):
            self.bar.set_postfix_str(self.names[self.done])
        else:
            self.bar.close()

    def close(self):
        self.bar.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False

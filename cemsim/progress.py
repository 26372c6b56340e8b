"""Progress of long runs on stderr (tqdm), never on stdout (which carries the tables and ``--json``).

:func:`progress_bar` is a tqdm bar with a total; :class:`Steps` counts the named steps of a command (building the
model, solving the modes, the banded MSE, ...), each shown as it runs. Both are shown on a terminal only (tqdm's
``disable=None``), so logs and captured output stay clean.

>>> with Steps("demo", ["model", "modes"], enabled=False) as steps:
...     steps.advance()
...     steps.advance()
>>> steps.done
2
"""

from __future__ import annotations

import sys

__all__ = ["Steps", "progress_bar"]


def progress_bar(total, desc, unit="step", enabled=True):
    """A tqdm bar on stderr with ``total`` (shown on a terminal only; never when ``enabled`` is False)."""
    from tqdm import tqdm

    return tqdm(total=total, desc=desc, unit=unit, leave=False, file=sys.stderr, disable=None if enabled else True)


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

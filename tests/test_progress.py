"""Progress of long runs goes to stderr with a total, never to stdout (issue 18, item 6)."""

from __future__ import annotations

import io

import pytest


def _square(x):
    return x * x


def test_cluster_progress_is_a_bar_on_stderr_not_dask_on_stdout(capsys):
    distributed = pytest.importorskip("distributed")
    from cemsim.parallel import evaluate_cases

    with distributed.Client(processes=False, dashboard_address=None, n_workers=1, threads_per_worker=1) as client:
        results, backend = evaluate_cases(_square, [1, 2, 3], client=client, progress=True, desc="squares")
    out, err = capsys.readouterr()
    assert results == [1, 4, 9] and backend.startswith(("inproc://", "tcp://"))
    assert out == ""
    assert "squares" in err and "0/3" in err  # the total (later updates are throttled by tqdm)


class _Terminal(io.StringIO):
    def isatty(self):
        return True


def test_steps_show_their_total_on_a_terminal(monkeypatch):
    import sys

    from cemsim.progress import Steps

    fake = _Terminal()
    monkeypatch.setattr(sys, "stderr", fake)
    with Steps("mse", ["structure", "banded MSE", "exact check"]) as steps:
        steps.advance()
    text = fake.getvalue()
    assert "mse" in text and "0/3" in text and "1/3" in text and "banded MSE" in text


def test_steps_are_silent_off_a_terminal(capsys):
    from cemsim.progress import Steps

    with Steps("mse", ["a", "b"]) as steps:
        steps.advance()
        steps.advance()
    out, err = capsys.readouterr()
    assert out == "" and err == ""

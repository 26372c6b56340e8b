"""Progress of long runs goes to stderr with a total, never to stdout (issue 18, item 6)."""

from __future__ import annotations

import io

import pytest


def _square(x):
    return x * x


class _Terminal(io.StringIO):
    def isatty(self):
        return True


@pytest.fixture
def terminal(monkeypatch):
    """Call it in the test (after pytest's capture took stderr) to make stderr a terminal, as a user at a shell has
    it, with CEMSIM_PROGRESS unset; it returns the terminal."""
    import sys

    def use():
        monkeypatch.delenv("CEMSIM_PROGRESS", raising=False)
        fake = _Terminal()
        monkeypatch.setattr(sys, "stderr", fake)
        return fake

    return use


def test_cluster_progress_is_a_bar_on_stderr_not_dask_on_stdout(capsys, terminal):
    distributed = pytest.importorskip("distributed")
    from cemsim.parallel import evaluate_cases

    fake = terminal()
    with distributed.Client(processes=False, dashboard_address=None, n_workers=1, threads_per_worker=1) as client:
        results, backend = evaluate_cases(_square, [1, 2, 3], client=client, progress=True, desc="squares")
    out, _ = capsys.readouterr()
    err = fake.getvalue()
    assert results == [1, 4, 9] and backend.startswith(("inproc://", "tcp://"))
    assert out == ""
    assert "squares" in err and "0/3" in err  # the total (later updates are throttled by tqdm)


def test_one_rule_for_every_bar_a_terminal_or_cemsim_progress(monkeypatch, capsys):
    """The bars of the pipeline (here the serial case loop of whatif/sensitivity) and of the commands (Steps) are
    drawn on a terminal only, unless CEMSIM_PROGRESS says otherwise; progress=False (--json) always wins."""
    import sys

    from cemsim.parallel import evaluate_cases
    from cemsim.progress import ENV, Steps, progress_enabled

    monkeypatch.delenv(ENV, raising=False)
    assert not progress_enabled(stream=io.StringIO()) and progress_enabled(stream=_Terminal())
    assert not progress_enabled(False, stream=_Terminal())
    monkeypatch.setenv(ENV, "1")
    assert progress_enabled(stream=io.StringIO()) and not progress_enabled(False, stream=io.StringIO())
    monkeypatch.setenv(ENV, "0")
    assert not progress_enabled(stream=_Terminal())
    monkeypatch.delenv(ENV)

    def run():
        results, _ = evaluate_cases(_square, [1, 2, 3], progress=True, desc="squares")
        with Steps("steps", ["a", "b"]) as steps:
            steps.advance()
        return results

    assert run() == [1, 4, 9]
    assert capsys.readouterr() == ("", "")  # captured (not a terminal): nothing
    monkeypatch.setenv(ENV, "1")
    run()
    out, err = capsys.readouterr()
    assert out == "" and "squares" in err and "0/3" in err and "steps" in err and "0/2" in err
    monkeypatch.delenv(ENV)
    fake = _Terminal()
    monkeypatch.setattr(sys, "stderr", fake)
    run()
    assert "0/3" in fake.getvalue() and "0/2" in fake.getvalue()


def test_the_commands_show_their_steps_with_a_total(terminal, capsys, tmp_path):
    """openloop, plant and view modes: a bar of their steps on stderr (a terminal), the table on stdout."""
    from conftest import FREE_TRUSS_TOML

    from cemsim.cli import main

    model = tmp_path / "free.toml"
    model.write_text(FREE_TRUSS_TOML, encoding="utf-8")
    fake = terminal()
    runs = {"view modes": (["view", "modes", "--model", str(model), "--modes", "7", "--frames", "4", "--fmax", "120",
                            "--out", str(tmp_path / "m.html")], "0/3", "page"),
            "plant": (["plant"], "0/3", "modes"),
            "openloop": (["openloop"], "0/3", "undamped LOS")}
    for name, (argv, total, step) in runs.items():
        fake.seek(0)
        fake.truncate()
        assert main(argv) == 0
        err = fake.getvalue()
        out = capsys.readouterr().out
        assert name in err and total in err and step in err, (name, err)
        assert "\r" not in out and total not in out  # the bar never goes to stdout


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

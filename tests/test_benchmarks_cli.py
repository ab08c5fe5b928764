"""`./run.sh bench`'s own arguments: help and unknown names, before any benchmark runs."""

from __future__ import annotations

import pytest

from tests.benchmarks.__main__ import available, run


def test_help_lists_the_benchmarks_and_runs_none(capsys: pytest.CaptureFixture[str]) -> None:
    # once "unknown benchmark(s): --help"
    assert run(["--help"]) == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: ./run.sh bench [NAME ...]")
    assert f"available: {', '.join(available())}" in out
    assert "== benchmark" not in out


def test_an_unknown_name_is_refused_on_stderr(capsys: pytest.CaptureFixture[str]) -> None:
    assert run(["nope"]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    assert captured.err.startswith("unknown benchmark(s): nope; available: ")

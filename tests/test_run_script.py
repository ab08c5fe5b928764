"""`./run.sh`'s own arguments: help and an unknown job are answered before anything is built."""

from __future__ import annotations

import os
import shutil
import subprocess
from pathlib import Path

import pytest

RUN_SH = Path(__file__).resolve().parents[1] / "run.sh"


def run_sh(tmp_path: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """run.sh alone in an empty folder, with a Python that cannot make a .venv."""
    script = tmp_path / "run.sh"
    shutil.copy(RUN_SH, script)
    env = {**os.environ, "PYTHON": "false"}
    return subprocess.run(["bash", str(script), *args], capture_output=True, text=True,
                          env=env, timeout=30, check=False)


@pytest.mark.parametrize("flag", ["--help", "-h", "help"])
def test_help_lists_the_jobs_exit_0_and_builds_nothing(tmp_path, flag):
    # once: the .venv built (a minute), then the usage on stderr and exit 2
    done = run_sh(tmp_path, flag)
    assert done.returncode == 0, done.stderr
    assert done.stdout.startswith("usage: ./run.sh demo|test|bench [ARGS...]\n")
    for job in ("demo", "test", "bench"):
        assert f"  ./run.sh {job} " in done.stdout
    assert done.stderr == ""
    assert not (tmp_path / ".venv").exists()


@pytest.mark.parametrize(("args", "first_line"), [
    (["tests"], "run.sh: unknown job 'tests'"),
    ([], "usage: ./run.sh demo|test|bench [ARGS...]"),
])
def test_an_unknown_or_missing_job_is_refused_exit_2_and_builds_nothing(tmp_path, args,
                                                                        first_line):
    done = run_sh(tmp_path, *args)
    assert done.returncode == 2
    assert done.stdout == ""
    assert done.stderr.splitlines()[0] == first_line
    assert "usage: ./run.sh demo|test|bench [ARGS...]" in done.stderr
    assert not (tmp_path / ".venv").exists()

#!/usr/bin/env bash
# One entry point for a fresh machine: makes .venv, installs coop-fc with its dev tools, runs a job.
# usage: ./run.sh demo|test|bench [ARGS...]
#   ./run.sh demo   the main job: a full SITL mission, two drones carrying the bar (coop-fc demo ARGS)
#   ./run.sh test   lint, type check of coop_fc, sitl (strict) and tests, then pytest ARGS
#                   (no ARGS: the suite, the tests without real processes on every core first)
#   ./run.sh bench  the benchmarks (speed and latency targets; ./run.sh bench --help lists them)
set -euo pipefail
cd "$(dirname "$0")"
usage() {
    sed -n '/^# usage:/,/^[^#]/s/^# //p' "$0"
}
# The job first, so that asking for help or mistyping a job builds nothing.
case "${1:-}" in
    demo|test|bench) ;;
    -h|--help|help)
        usage
        exit 0 ;;
    *)
        [ -n "${1:-}" ] && echo "run.sh: unknown job '$1'" >&2
        usage >&2
        exit 2 ;;
esac
python=${PYTHON:-python3}
if [ ! -x .venv/bin/python ]; then
    echo "run.sh: creating .venv with $($python --version)"
    "$python" -m venv .venv
fi
stamp=.venv/.installed-$(sha1sum pyproject.toml | cut -c1-12)
if [ ! -f "$stamp" ]; then
    echo "run.sh: installing coop-fc and its dependencies into .venv"
    .venv/bin/python -m pip install --quiet --upgrade pip
    .venv/bin/python -m pip install --quiet -e '.[dev]'
    touch "$stamp"
fi
export PATH="$PWD/.venv/bin:$PATH"
job=$1
shift
case "$job" in
    demo)
        exec coop-fc demo "$@" ;;
    test)
        ruff check coop_fc sitl tests
        mypy
        if [ $# -eq 0 ]; then
            # The whole suite: the tests without real processes on every core at once, then
            # the real-time ones (real processes, sockets and clocks) one after another.
            python -m pytest -m "not process" -n auto
            exec python -m pytest -m process
        fi
        exec python -m pytest "$@" ;;
    bench)
        exec python -m tests.benchmarks "$@" ;;
esac

#!/bin/sh
# Set up a local virtual environment (.venv) and run the benchmark or the tests.
#   sh run.sh bench [coilbench options]   -> coilbench, default report into ./reports
#   sh run.sh test  [pytest options]      -> ruff, mypy and the pytest suite
set -eu
cd "$(dirname "$0")"
PY=${PYTHON:-python3}
VENV=.venv
STAMP=$VENV/.coilbench-installed
if [ ! -x "$VENV/bin/python" ]; then
    "$PY" -m venv "$VENV"
fi
want=$(cat pyproject.toml | "$VENV/bin/python" -c "import hashlib,sys; print(hashlib.sha256(sys.stdin.buffer.read()).hexdigest())")
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$want" ]; then
    "$VENV/bin/python" -m pip install --quiet --upgrade pip
    "$VENV/bin/python" -m pip install --quiet -e ".[dev]"
    echo "$want" > "$STAMP"
fi
cmd=${1:-bench}
[ $# -gt 0 ] && shift
case "$cmd" in
    bench)
        exec "$VENV/bin/coilbench" "$@"
        ;;
    test)
        "$VENV/bin/ruff" check allocator plants benchmarks tests
        "$VENV/bin/ruff" format --check allocator plants benchmarks tests
        "$VENV/bin/mypy"
        exec "$VENV/bin/python" -m pytest "$@"
        ;;
    *)
        echo "usage: sh run.sh bench|test [options]" >&2
        exit 2
        ;;
esac

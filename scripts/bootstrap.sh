#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment in .venv and install the project into it.
#
# Finds a Python >= 3.12 by itself: first on PATH (python3.13, python3.12, python3), then under pyenv.
# Re-installs only when pyproject.toml changed (a hash stamp inside .venv). Sourced or executed:
#   bash scripts/bootstrap.sh        # prints the venv's python on the last line
set -euo pipefail

ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
VENV="${DDPM_HEAD_VENV:-$ROOT/.venv}"

py_ok() {  # $1: an interpreter, $2: "exact" for 3.12 only; prints its real path when it is Python >= 3.12
    local cond='sys.version_info >= (3, 12)'
    [ "${2:-}" = exact ] && cond='sys.version_info[:2] == (3, 12)'
    "$1" -c "import sys, venv; assert $cond; print(sys.executable)" 2>/dev/null
}

candidates() {  # interpreters on PATH first, then under pyenv
    local c
    for c in python3.12 python3 python3.13 python3.14; do
        command -v "$c" 2>/dev/null || true
    done
    if command -v pyenv >/dev/null 2>&1; then
        ls -d "$(pyenv root)"/versions/3.1[2-9]*/bin/python3 2>/dev/null | sort -V || true
    fi
}

find_python() {  # lerobot 0.6.1 is tested on 3.12: prefer it, else any newer Python
    local mode c
    for mode in exact any; do
        for c in $(candidates); do
            if py_ok "$c" "$mode"; then return 0; fi
        done
    done
    return 1
}

if [ ! -x "$VENV/bin/python" ]; then
    if ! PY="$(find_python)"; then
        echo "error: lerobot 0.6.1 needs Python >= 3.12, and none was found on PATH or under pyenv." >&2
        echo "       Install one (e.g. 'pyenv install 3.12' or your distribution's python3.12 + python3.12-venv)" >&2
        echo "       and run this command again." >&2
        exit 1
    fi
    echo "[bootstrap] creating $VENV with $PY ($("$PY" --version))" >&2
    "$PY" -m venv "$VENV"
fi

STAMP="$VENV/.ddpm_head_installed"
HASH="$(sha256sum "$ROOT/pyproject.toml" | cut -d' ' -f1)"
if [ ! -f "$STAMP" ] || [ "$(cat "$STAMP")" != "$HASH" ]; then
    echo "[bootstrap] installing the project and its test extra into $VENV (first time: a few minutes)" >&2
    "$VENV/bin/python" -m pip install --quiet --upgrade pip >&2
    "$VENV/bin/python" -m pip install --quiet -e "$ROOT[test]" >&2
    echo "$HASH" > "$STAMP"
fi
echo "$VENV/bin/python"

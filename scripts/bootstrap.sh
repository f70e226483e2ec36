#!/usr/bin/env bash
# Create (or reuse) the project's virtual environment in .venv and install the project into it.
#
# Finds a Python >= 3.12 by itself: first on PATH (python3.12, python3, python3.13, ...), then under pyenv.
# Re-installs only when pyproject.toml changed (a hash stamp inside .venv); pip's output goes to
# .venv/pip-install.log and is shown only when the install fails. Also makes sure FFmpeg's shared libraries
# are there for torchcodec, LeRobot's video decoder (see ensure_ffmpeg below). Executed as
#   bash scripts/bootstrap.sh        # prints the venv's python on the last line
# DDPM_HEAD_VENV=/path moves the venv; DDPM_HEAD_NO_APT=1 never calls apt-get.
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
    LOG="$VENV/pip-install.log"
    echo "[bootstrap] installing the project and its test extra into $VENV (first time: a few minutes; log: $LOG)" >&2
    if ! { "$VENV/bin/python" -m pip install --upgrade pip \
        && "$VENV/bin/python" -m pip install -e "$ROOT[test]"; } >"$LOG" 2>&1; then
        grep -v "^WARNING: Location .* is ignored" "$LOG" | tail -n 40 >&2
        echo "error: installing the project failed (the lines above; the whole log: $LOG)." >&2
        exit 1
    fi
    echo "$HASH" > "$STAMP"
fi

# torchcodec, LeRobot's default video decoder, loads the system's FFmpeg libraries (libavutil, libavcodec, ...).
# Without them every LeRobot command prints torchcodec's loading traceback (twice) before LeRobot falls back to
# PyAV, which works but reads like a crash. Install them where this machine allows it (root with apt-get);
# otherwise say once what to install.
ensure_ffmpeg() {
    if ldconfig -p 2>/dev/null | grep -q 'libavdevice\.so\.'; then return 0; fi
    if [ "${DDPM_HEAD_NO_APT:-0}" != 1 ] && [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null 2>&1; then
        echo "[bootstrap] installing FFmpeg's libraries for torchcodec (apt-get install ffmpeg; log: $VENV/apt.log)" >&2
        if { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends ffmpeg; } \
            >"$VENV/apt.log" 2>&1; then
            return 0
        fi
        echo "[bootstrap] apt-get could not install ffmpeg (see $VENV/apt.log)." >&2
    fi
    echo "[bootstrap] note: FFmpeg's libraries are missing, so LeRobot decodes videos with PyAV and prints" \
        "torchcodec's loading error first. To silence it: sudo apt-get install ffmpeg (Debian/Ubuntu)." >&2
}
ensure_ffmpeg
echo "$VENV/bin/python"

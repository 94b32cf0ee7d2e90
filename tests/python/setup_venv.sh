#!/usr/bin/env bash
# Creates a Python environment for the tests that run real MAVLink clients:
#   setup_venv.sh            pymavlink (tests/pymavlink_interop.rs): requirements.txt -> <target>/pyenv
#   setup_venv.sh mavsdk     MAVSDK-Python (tests/mavsdk_offboard.rs): requirements-mavsdk.txt -> <target>/pyenv-mavsdk
#   setup_venv.sh mavproxy   MAVProxy (tests/mavproxy_interop.rs): requirements-mavproxy.txt -> <target>/pyenv-mavproxy
# <target> is $CARGO_TARGET_DIR (default: <repo>/target). Each requirements file pins every package
# the venv gets, dependencies included, and is installed with --no-deps: nothing unlisted comes in
# (MAVProxy declares matplotlib, opencv, vtk and more for its GUI modules, 1 GB that a headless
# run never imports). Idempotent: a stamp file holds the sha256 of the requirements file, and a
# second run with the same requirements and a working venv does nothing. Messages go to stderr;
# stdout stays empty.
# Environment: CARGO_TARGET_DIR (relative paths are taken from the current directory, as cargo does),
# PYTHON (the interpreter that creates the venv, default python3).
set -euo pipefail

say() { echo "setup_venv: $*" >&2; }
die() { echo "setup_venv: error: $*" >&2; exit 1; }

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
repo="$(cd "$here/../.." && pwd)"
name="${1:-}"
case "$name" in
    "") req="$here/requirements.txt"; dir=pyenv; check='import pymavlink.mavutil' ;;
    mavsdk) req="$here/requirements-mavsdk.txt"; dir=pyenv-mavsdk; check='import mavsdk, mavsdk.offboard' ;;
    mavproxy) req="$here/requirements-mavproxy.txt"; dir=pyenv-mavproxy; check='import MAVProxy, pexpect, pymavlink.mavutil' ;;
    *) echo "setup_venv: error: unknown environment '$name' (none, mavsdk or mavproxy)" >&2; exit 2 ;;
esac

target="${CARGO_TARGET_DIR:-$repo/target}"
case "$target" in /*) ;; *) target="$PWD/$target" ;; esac
venv="$target/$dir"
stamp="$venv/.requirements.sha256"
py="$venv/bin/python"

[ -f "$req" ] || die "missing $req"
want="$(sha256sum "$req" | cut -d' ' -f1)"

# Up to date: the stamp matches and the venv's interpreter runs and imports pymavlink (a venv copied
# from elsewhere works when it does; one with a dangling interpreter or lost packages is rebuilt).
up_to_date() {
    [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ] && [ -x "$py" ] && "$py" -c "$check" 2>/dev/null
}

if up_to_date; then
    say "up to date: $venv"
    exit 0
fi

mkdir -p "$target"
# Serialise concurrent runs (two test processes sharing a target dir) where flock exists.
if command -v flock >/dev/null 2>&1; then
    exec 9>"$target/$dir.lock"
    flock 9
    if up_to_date; then
        say "up to date: $venv (made by a concurrent run)"
        exit 0
    fi
fi

base="${PYTHON:-python3}"
command -v "$base" >/dev/null 2>&1 \
    || die "'$base' not found: install Python 3 (Debian: apt-get install python3 python3-venv)"
"$base" -c 'import sys; sys.exit(0 if sys.version_info >= (3, 8) else 1)' 2>/dev/null \
    || die "'$base' is not Python >= 3.8 ($("$base" --version 2>&1 || true))"
"$base" -c 'import venv, ensurepip' 2>/dev/null \
    || die "'$base' has no working venv/ensurepip module (Debian: apt-get install python3-venv)"

if [ -e "$venv" ]; then
    say "requirements changed or venv broken: recreating $venv"
    rm -rf "$venv"
fi
say "creating venv $venv with $("$base" --version 2>&1)"
"$base" -m venv "$venv" >&2 || die "'$base -m venv $venv' failed (Debian: apt-get install python3-venv)"
say "installing $(grep -Ev '^\s*(#|$)' "$req" | tr '\n' ' ')"
"$py" -m pip install --disable-pip-version-check --no-input --quiet --no-deps -r "$req" >&2 \
    || die "pip install -r $req failed (PyPI reachable?)"
"$py" -c "$check" >&2 || die "'$check' fails in $venv"
echo "$want" >"$stamp"
say "done: $venv"

#!/usr/bin/env bash
# Makes (once) the Python venv of the `arm_control` package (python/):
# ${CARGO_TARGET_DIR:-target}/python-venv with PyPI iceoryx2==0.10.0 (the
# bindings of the iceoryx2 our processes are built with), numpy and pytest,
# then installs ./python into it (again on every call, so the venv always
# holds the package as it is in the tree). Prints the venv's python. Used by
# scripts/test.sh (the package's tests and the external-law system tests).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
target="${CARGO_TARGET_DIR:-$root/target}"
case "$target" in /*) ;; *) target="$root/$target" ;; esac
venv="$target/python-venv"
py="$venv/bin/python"
want='import iceoryx2, numpy, pytest, setuptools, wheel, sys; from importlib.metadata import version; sys.exit(version("iceoryx2") != "0.10.0")'
if ! { [ -x "$py" ] && "$py" -c "$want" 2>/dev/null; }; then
  echo "python-venv: installing iceoryx2==0.10.0, numpy, pytest into $venv" >&2
  rm -rf "$venv"
  python3 -m venv "$venv" >&2
  "$venv/bin/pip" install --quiet --disable-pip-version-check \
    iceoryx2==0.10.0 'numpy>=1.24' 'pytest>=7' 'setuptools>=61' wheel >&2
fi
# Built from a copy: setuptools writes build/ and *.egg-info next to the
# sources, and the tests must leave the tree as it was.
src=$(mktemp -d)
trap 'rm -rf "$src"' EXIT
cp -r "$root/python/." "$src/"
rm -rf "$src/build" "$src"/*.egg-info
"$venv/bin/pip" install --quiet --disable-pip-version-check --no-deps --no-build-isolation \
  --force-reinstall "$src" >&2
echo "$py"

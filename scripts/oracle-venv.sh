#!/usr/bin/env bash
# Makes (once) the Python venv that holds the dynamics oracle, Pinocchio:
# ${CARGO_TARGET_DIR:-target}/oracle-venv with pin==4.1.0 from PyPI (binary
# wheels, no compiler), about 250 MB, kept out of the repo. Prints the venv's
# python. Used by scripts/test.sh (the live oracle test) and by
# scripts/pinocchio-bench.sh (Pinocchio's C++ headers and libraries are in the
# same wheel).
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
target="${CARGO_TARGET_DIR:-$root/target}"
case "$target" in /*) ;; *) target="$root/$target" ;; esac
venv="$target/oracle-venv"
py="$venv/bin/python"
if [ -x "$py" ] && "$py" -c 'import pinocchio, sys; sys.exit(pinocchio.__version__ != "4.1.0")' 2>/dev/null; then
  echo "$py"; exit 0
fi
echo "oracle-venv: installing pin==4.1.0 into $venv" >&2
rm -rf "$venv"
python3 -m venv "$venv" >&2
"$venv/bin/pip" install --quiet --disable-pip-version-check pin==4.1.0 >&2
"$py" -c 'import pinocchio; print("oracle-venv: pinocchio", pinocchio.__version__, file=__import__("sys").stderr)'
echo "$py"

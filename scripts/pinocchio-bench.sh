#!/usr/bin/env bash
# Builds (once, cached) Pinocchio's side of bench-dynamics: bench/pinocchio/
# bench_pinocchio.cpp with g++ -O3 against the pin==4.1.0 wheel's headers and
# libpinocchio_default.so (scripts/oracle-venv.sh), Debian's Eigen and urdfdom
# headers. Prints the binary's path. No -march=native: the wheel is built
# without AVX, and Eigen's alignment must match it (the binary segfaults
# otherwise). About 2.5 CPU-minutes the first time; rebuilt only when the
# source or this script changes.
set -euo pipefail
root=$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)
target="${CARGO_TARGET_DIR:-$root/target}"
case "$target" in /*) ;; *) target="$root/$target" ;; esac
py=$("$root/scripts/oracle-venv.sh")
prefix=$("$py" -c 'import pathlib, sys; print(next(p for p in map(pathlib.Path, sys.path) if (p / "cmeel.prefix").is_dir()) / "cmeel.prefix")')
src="$root/bench/pinocchio/bench_pinocchio.cpp"
out="$target/pinocchio-bench"
mkdir -p "$out"
key=$(cat "$src" "${BASH_SOURCE[0]}" | sha256sum | cut -c1-16)
bin="$out/bench-pinocchio-$key"
if [ -x "$bin" ]; then echo "$bin"; exit 0; fi
if [ ! -f /usr/include/eigen3/Eigen/Core ] || [ ! -f /usr/include/urdf_model/model.h ]; then
  echo "pinocchio-bench: installing libeigen3-dev liburdfdom-headers-dev (apt)" >&2
  apt-get install -y -q libeigen3-dev liburdfdom-headers-dev >&2 \
    || { apt-get update -q >&2 && apt-get install -y -q libeigen3-dev liburdfdom-headers-dev >&2; }
fi
echo "pinocchio-bench: compiling $src (g++ -O3, ~2.5 CPU-minutes)" >&2
g++ -O3 -DNDEBUG -std=c++17 \
  -DBOOST_MPL_LIMIT_LIST_SIZE=30 -DBOOST_MPL_LIMIT_VECTOR_SIZE=30 \
  -DBOOST_MPL_CFG_NO_PREPROCESSED_HEADERS -DBOOST_FUSION_INVOKE_MAX_ARITY=12 \
  -DPINOCCHIO_ENABLE_TEMPLATE_INSTANTIATION -DPINOCCHIO_WITH_URDFDOM \
  -I"$prefix/include" -I/usr/include/eigen3 \
  "$src" -o "$bin.tmp" \
  -L"$prefix/lib" -Wl,-rpath,"$prefix/lib" -lpinocchio_default -lpinocchio_parsers
mv "$bin.tmp" "$bin"
echo "$bin"

#!/usr/bin/env bash
# Install granflow as a user does: build the sdist, a wheel from that sdist, install the wheel
# into a fresh virtual environment, and run the commands a new user runs first from a
# directory outside the source tree. Usage: .ci/wheel_smoke.sh [PYTHON]
set -euo pipefail
src="$(cd "$(dirname "$0")/.." && pwd)"
py="${1:-python3}"
work="$(mktemp -d /tmp/granflow-wheel.XXXXXX)"
trap 'rm -rf "$work"' EXIT
"$py" -m venv "$work/build-env"
"$work/build-env/bin/pip" install -q build
"$work/build-env/bin/python" -m build -q --outdir "$work/dist" "$src" 2>&1 | tee "$work/build.log" >/dev/null
if grep -q "would be ignored" "$work/build.log"; then
  echo "wheel_smoke: setuptools warns that a package would be ignored" >&2; exit 1
fi
wheel="$(ls "$work"/dist/granflow-*.whl)"
"$py" -m venv "$work/venv"
"$work/venv/bin/pip" install -q "$wheel"
cd "$work"  # outside the tree: nothing can come from the checkout
g="$work/venv/bin/granflow"
set -x
"$g" --version
"$g" --help >/dev/null
"$g" experiments
"$g" new ssh-open -o "$work/X"
test -f "$work/X/params.json" -a -f "$work/X/in.lammps" -a -f "$work/X/experiment.toml"
"$g" sweep --list
"$g" sweep --example newton-column-en-N -o "$work/campaign" >/dev/null
"$g" validate --engine lammps collision
set +x
echo "wheel_smoke: the installed wheel works ($(basename "$wheel"))"

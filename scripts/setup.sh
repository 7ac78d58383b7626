#!/usr/bin/env bash
# Creates the virtual environment with every pinned dependency and the system libraries open3d needs.
# Safe to run again: it only installs what is missing.
set -euo pipefail
PY=${PY:-python3}
VENV=${VENV:-.venv}
cd "$(dirname "$0")/.."

need_apt=()
for lib in libgomp.so.1 libusb-1.0.so.0; do
  ldconfig -p | grep -q "$lib" || need_apt+=("$lib")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing system libraries for open3d (${need_apt[*]})"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libgomp1 libusb-1.0-0 >/dev/null
fi

if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e ".[service,dev]"
echo "setup: ready ($VENV)"

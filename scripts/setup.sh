#!/usr/bin/env bash
# Creates the virtual environment with every pinned dependency and the system libraries open3d needs.
# Safe to run again: it only installs what is missing.
set -euo pipefail
PY=${PY:-python3}
VENV=${VENV:-.venv}
cd "$(dirname "$0")/.."

# Shared libraries open3d's wheel links against, and the Debian packages that carry them.
declare -A OPEN3D_LIBS=([libgomp.so.1]=libgomp1 [libusb-1.0.so.0]=libusb-1.0-0 [libGL.so.1]=libgl1
                        [libEGL.so.1]=libegl1 [libX11.so.6]=libx11-6)
need_apt=()
for lib in "${!OPEN3D_LIBS[@]}"; do
  ldconfig -p | grep -q "$lib" || need_apt+=("${OPEN3D_LIBS[$lib]}")
done
if [ ${#need_apt[@]} -gt 0 ]; then
  echo "setup: installing system libraries for open3d (${need_apt[*]})"
  SUDO=""
  [ "$(id -u)" -ne 0 ] && SUDO="sudo"
  $SUDO apt-get update -qq
  DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq "${need_apt[@]}" >/dev/null
fi

if [ ! -x "$VENV/bin/python" ]; then
  "$PY" -m venv "$VENV"
fi
"$VENV/bin/python" -m pip install -q --upgrade pip
"$VENV/bin/python" -m pip install -q -e ".[service,dev]"
echo "setup: ready ($VENV)"

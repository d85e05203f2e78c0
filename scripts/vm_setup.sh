#!/usr/bin/env bash
# Installs what the real-SocketCAN test needs: qemu, kmod, can-utils, virtme-ng, and a Debian kernel
# (which has vcan.ko) extracted into .cache/fsgw-kernel. Idempotent.
set -euo pipefail
cd "$(dirname "$0")/.."
need=()
command -v qemu-system-x86_64 >/dev/null || need+=(qemu-system-x86)
command -v depmod >/dev/null || need+=(kmod)
command -v candump >/dev/null || need+=(can-utils)
[ -x /bin/busybox ] || need+=(busybox-static)
if [ ${#need[@]} -gt 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq "${need[@]}" >/dev/null
fi
PY=${VENV_PY:-.venv/bin/python}
# pinned: the version the VM tests were written against (its CLI, exit codes and --rwdir behaviour)
"$PY" -m pip install --quiet --disable-pip-version-check "virtme-ng==1.42"
K=.cache/fsgw-kernel
if ! ls "$K"/boot/vmlinuz-* >/dev/null 2>&1; then
    mkdir -p "$K" .cache/deb
    pkg=$(apt-cache depends linux-image-amd64 | awk '/Depends: linux-image/{print $2; exit}')
    (cd .cache/deb && apt-get download "$pkg" 2>/dev/null)
    dpkg -x .cache/deb/"$pkg"_*.deb "$K"
fi
ls "$K"/boot/vmlinuz-*

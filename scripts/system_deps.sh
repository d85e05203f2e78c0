#!/usr/bin/env bash
# The system packages the whole test suite uses, installed once before the tests start (the tests
# would install them themselves, but two apt-get runs at once would fight over the dpkg lock):
# Debian's Chromium (dashboard browser test), systemd (systemd-analyze), qemu + virtme-ng + a Debian
# kernel (real SocketCAN tests), openssl (TLS test). Needs root; without root it does nothing.
set -euo pipefail
cd "$(dirname "$0")/.."
if [ "$(id -u)" != 0 ]; then
    echo "system_deps: not root, skipping system packages (the tests that need them will say so)" >&2
    exit 0
fi
need=()
command -v systemd-analyze >/dev/null || need+=(systemd)
command -v openssl >/dev/null || need+=(openssl)
if [ ${#need[@]} -gt 0 ]; then
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq
    apt-get install -y -qq --no-install-recommends "${need[@]}" >/dev/null
fi
bash scripts/browser_setup.sh >/dev/null
VENV_PY=${VENV_PY:-.venv/bin/python} bash scripts/vm_setup.sh >/dev/null

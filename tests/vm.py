"""Running a shell script inside a virtme-ng VM (a Debian kernel with vcan.ko, this machine's root file
system) with vcan0 (CAN FD) up; the script's output and results go to a shared folder. vng's own exit code
means nothing here, so callers judge the files the script wrote ("rc" when it got to its end)."""

from __future__ import annotations

import glob
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def vm_setup() -> tuple[str, str]:
    """The kernel and the vng binary (scripts/vm_setup.sh installs what is missing)."""
    r = subprocess.run(["bash", str(ROOT / "scripts" / "vm_setup.sh")], capture_output=True, text=True,
                       env=dict(os.environ, VENV_PY=sys.executable))
    assert r.returncode == 0, r.stdout + r.stderr
    kernels = sorted(glob.glob(str(ROOT / ".cache" / "fsgw-kernel" / "boot" / "vmlinuz-*")))
    assert kernels, "no kernel extracted"
    vng = shutil.which("vng", path=str(Path(sys.executable).parent) + os.pathsep + os.environ.get("PATH", ""))
    assert vng, "virtme-ng (vng) not installed"
    return kernels[-1], vng


def run_in_vm(out: Path, body: str, timeout: float) -> str:
    """Run ``body`` (bash, after vcan0 is up, in the repository) in a VM; returns its log. The body must
    end with ``echo done > {out}/rc``."""
    kernel, vng = vm_setup()
    script = out / "run.sh"
    script.write_text(f"#!/bin/bash\nexec > {out}/log 2>&1\nset -x\n"
                      "modprobe vcan && ip link add dev vcan0 type vcan && ip link set vcan0 mtu 72 && "
                      f"ip link set vcan0 up\ncd {ROOT}\n" + textwrap.dedent(body))
    script.chmod(0o755)
    # vng runs its helpers (virtme-run, ...) by name: they live next to it, in the venv's bin
    env = dict(os.environ, PATH=str(Path(vng).parent) + os.pathsep + os.environ.get("PATH", ""))
    r = subprocess.run([vng, "--run", kernel, "--user", "root", "--disable-kvm", "--memory", "2G", "--rwdir", str(out),
                        "--exec", f"bash {script}"], capture_output=True, text=True, timeout=timeout, env=env)
    if (out / "log").exists():
        return (out / "log").read_text()
    return f"the script never started; vng said:\n{r.stdout[-2000:]}\n{r.stderr[-2000:]}"

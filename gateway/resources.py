"""The files a configuration names, read and checked: the TOML file itself, the road map and the SecOC keys.
Files that anyone but their owner could have written are refused."""

from __future__ import annotations

import os
import stat
import sys
import time
from pathlib import Path

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

from verifier import RoadMap

from .config import Config, ConfigError, SecOCConfig, parse_config
from .secoc import KeyFileError, SecOC, gateway_view, load_keys


def load_config(path: str | os.PathLike, trusted_only: bool = True) -> Config:
    """Read and validate a TOML file and the key file it names. With ``trusted_only``, refuse
    world-writable files."""
    p = Path(path)
    if trusted_only:
        check_trusted(p, "configuration")
    try:
        data = tomllib.loads(p.read_text(encoding="utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"{p}: {exc}") from exc
    cfg = parse_config(data, base=p.parent)
    check_key_file(cfg.secoc)
    return cfg


def road_map(cfg: Config, trusted_only: bool = True) -> RoadMap:
    """The map ``map.path`` names (a map file only if no one but its owner could have written it)."""
    ref = cfg.map_ref
    if ref.path is not None and trusted_only:
        check_trusted(ref.path, "road map")
    return ref.load()


def check_key_file(secoc: SecOCConfig) -> None:
    """The key file exists, is readable by this user only and holds every node's key (ConfigError)."""
    if not secoc.enabled:
        return
    try:
        load_keys(secoc.key_file)
    except KeyFileError as exc:
        raise ConfigError(f"secoc.key_file: {exc}") from exc


def secoc_of(secoc: SecOCConfig) -> SecOC | None:
    """The gateway's SecOC (keys read now; freshness values from the wall clock), None when disabled."""
    if not secoc.enabled:
        return None
    return gateway_view(load_keys(secoc.key_file), time.time_ns() // 1000)


def check_trusted(path: str | os.PathLike, what: str) -> None:
    """Refuse files that someone other than their owner could have written: a world-writable file, or a
    world-writable directory on the way to it without the sticky bit (anyone could swap the file)."""
    p = Path(path)
    try:
        st = p.stat()
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read {what} ({exc.strerror})") from exc
    if not stat.S_ISREG(st.st_mode):
        raise ConfigError(f"{p}: {what} is not a regular file")
    if st.st_mode & stat.S_IWOTH:
        raise ConfigError(f"{p}: refusing a world-writable {what} file")
    for d in p.resolve().parents:
        try:
            ds = d.stat()
        except OSError:
            continue
        if ds.st_mode & stat.S_IWOTH and not ds.st_mode & stat.S_ISVTX:
            raise ConfigError(f"{p}: refusing a {what} in the world-writable directory {d} (no sticky bit)")

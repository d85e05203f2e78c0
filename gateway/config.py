"""Gateway configuration: a decoded TOML document -> typed, validated ``Config`` (no I/O: the files it names
are read by ``gateway.resources``); errors name the key.

See ``systemd/fsgw.toml`` for a commented example with every key.
"""

from __future__ import annotations

import enum
import os
import tempfile
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

from verifier import MapRef, Params
from verifier.errors import ParameterError

from .command import CommandLaw
from .plausibility import EgoPlausibility
from .record import FORMATS


class ConfigError(ValueError):
    """An invalid configuration; the message names the key."""


class BudgetMode(enum.Enum):
    """How a cycle's compute budget is measured: by the wall clock (the service in real time) or by the
    verifier's work model (lock-step simulation and replay: the same inputs give the same run anywhere)."""

    WALL_CLOCK = "wall_clock"
    MODELLED = "modelled"


@dataclass(frozen=True)
class AdoptionConfig:
    """The independent check before a verified trajectory is adopted (gateway/independent.py)."""

    check: bool = True
    scene_dir: str = os.path.join(tempfile.gettempdir(), "fsgw-scenes")   # refused scenes (fsgw replay-scene) ...
    max_scene_files: int = 100          # ... at most this many


@dataclass(frozen=True)
class RecordConfig:
    """The service's CAN recording (gateway/record.py): what it receives and sends; off when no path."""

    path: str = ""                      # e.g. /var/log/fsgw/can.blf (the suffix picks the format)
    max_mb: float = 0.0                 # roll over at this size (0: never)
    max_minutes: float = 0.0            # ... or after this much recorded time (0: never)


@dataclass(frozen=True)
class EndpointConfig:
    """A server the gateway may run beside its loop ([metrics]: Prometheus, gateway/metrics.py;
    [foxglove]: the live scene, gateway/foxglove_view.py): off when ``listen`` is empty, loopback unless
    ``allow_remote``."""

    listen: str = ""                    # host:port, e.g. 127.0.0.1:9108
    allow_remote: bool = False

    @property
    def host_port(self) -> tuple[str, int]:
        host, port = self.listen.rsplit(":", 1)
        return host.strip("[]"), int(port)


@dataclass(frozen=True)
class CanConfig:
    interface: str = "virtual"          # virtual | socketcan | udp_multicast
    channel: str = "fsgw"
    fd: bool = True


@dataclass(frozen=True)
class ZenohConfig:
    enabled: bool = True
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    queue_size: int = 256
    allow_remote: bool = False          # listen endpoints other than loopback must be asked for explicitly
    tls_certificate: str = ""           # for tls/ endpoints: this node's certificate and key (PEM) ...
    tls_private_key: str = ""
    tls_root_ca: str = ""               # ... and the CA that peers' certificates must chain to


@dataclass(frozen=True)
class SecOCConfig:
    """[secoc]: authenticate every frame (gateway/secoc.py) with the keys of ``key_file`` (read by
    ``gateway.resources.secoc_of``)."""

    enabled: bool = False
    key_file: str = ""


@dataclass(frozen=True)
class Config:
    vehicle_id: str = "ego"
    map_path: str = "sample:straight_2lane_shoulder"
    can: CanConfig = field(default_factory=CanConfig)
    period_s: float = 0.05
    budget_s: float = 0.03
    ego_timeout_s: float = 0.06
    objects_timeout_s: float = 0.15
    traj_timeout_s: float = 0.3
    sensor_latency_s: float = 0.05
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    params: Params = field(default_factory=Params)
    status_period_s: float = 0.1
    max_delay_s: float = 0.1            # a frame later than this (by its sender timestamp) is rejected
    align_to_objects: bool = True       # phase-lock the cycle start to the object lists (gateway/schedule.py)
    align_offset_s: float = 0.001       # ... this long after a list is complete
    command: CommandLaw = field(default_factory=CommandLaw)   # GatewayCommand from the verified trajectory
    budget_mode: BudgetMode = BudgetMode.WALL_CLOCK
    adoption: AdoptionConfig = field(default_factory=AdoptionConfig)
    plausibility: EgoPlausibility = field(default_factory=EgoPlausibility)
    secoc: SecOCConfig = field(default_factory=SecOCConfig)
    record: RecordConfig = field(default_factory=RecordConfig)
    metrics: EndpointConfig = field(default_factory=EndpointConfig)
    foxglove: EndpointConfig = field(default_factory=EndpointConfig)

    def command_law(self) -> CommandLaw:
        """The command law with full braking at the vehicle's own limit."""
        return replace(self.command, brake_accel=self.params.vehicle.a_lon_min)

    @property
    def map_ref(self) -> MapRef:
        return MapRef.parse(self.map_path)


_TOP = {"vehicle_id", "can", "map", "cycle", "timeouts", "zenoh", "verifier", "command", "adoption",
        "plausibility", "secoc", "record", "metrics", "foxglove"}
_PLAUSIBILITY = {"a_bound": (0.1, 100.0), "yaw_rate_bound": (0.01, 10.0), "kappa_max": (0.001, 2.0),
                 "position_noise": (0.0, 100.0), "speed_noise": (0.0, 50.0), "heading_noise": (0.0, 3.2),
                 "reanchor_after": (0.1, 3600.0)}


def parse_config(data: Mapping[str, Any], base: Path | None = None) -> Config:
    """A Config from a decoded TOML document; relative paths are taken from ``base`` (the file's folder).
    Every problem is a ConfigError naming the key."""
    unknown = set(data) - _TOP
    if unknown:
        raise ConfigError(f"unknown key(s): {', '.join(sorted(unknown))}")
    return Config(vehicle_id=_vehicle_id(data), map_path=_map_path(data, base), can=_can(data), **_cycle(data),
                  **_timeouts(data), command=_command(data), zenoh=_zenoh(data, base), params=_params(data),
                  adoption=_adoption(data, base), plausibility=_plausibility(data), secoc=_secoc(data, base),
                  record=_record(data, base), metrics=_endpoint(data, "metrics", 9108),
                  foxglove=_endpoint(data, "foxglove", 8765))


def _under(base: Path | None, path: str) -> str:
    """``path`` as given if absolute (or no base), else resolved from ``base``."""
    return path if not path or base is None or Path(path).is_absolute() else str((base / path).resolve())


def _vehicle_id(data: Mapping) -> str:
    vid = _get(data, "vehicle_id", str, "ego")
    if not vid or not all(c.isalnum() or c in "-_" for c in vid):
        raise ConfigError("vehicle_id: use letters, digits, '-' and '_' only (it is a Zenoh key segment)")
    return vid


def _can(data: Mapping) -> CanConfig:
    can_t = _table(data, "can", {"interface", "channel", "fd"})
    iface = _get(can_t, "can.interface", str, "virtual", key="interface")
    if iface not in ("virtual", "socketcan", "udp_multicast"):
        raise ConfigError(f"can.interface: expected virtual, socketcan or udp_multicast, got {iface!r}")
    return CanConfig(interface=iface, channel=_get(can_t, "can.channel", str, "fsgw", key="channel"),
                     fd=_get(can_t, "can.fd", bool, True, key="fd"))


def _map_path(data: Mapping, base: Path | None) -> str:
    map_t = _table(data, "map", {"path"})
    map_path = _get(map_t, "map.path", str, "sample:straight_2lane_shoulder", key="path")
    return map_path if MapRef.parse(map_path).sample is not None else _under(base, map_path)


def _cycle(data: Mapping) -> dict:
    cyc = _table(data, "cycle", {"period_ms", "budget_ms", "status_period_ms", "align_to_objects",
                                 "align_offset_ms", "budget_mode"})
    mode = _get(cyc, "cycle.budget_mode", str, "wall_clock", key="budget_mode")
    if mode not in {m.value for m in BudgetMode}:
        raise ConfigError(f"cycle.budget_mode: expected wall_clock or modelled, got {mode!r}")
    period = _num(cyc, "cycle.period_ms", 50, 5, 1000, key="period_ms") / 1e3
    budget = _num(cyc, "cycle.budget_ms", 30, 1, 1000, key="budget_ms") / 1e3
    if budget >= period:
        raise ConfigError("cycle.budget_ms must be smaller than cycle.period_ms")
    return dict(period_s=period, budget_s=budget, budget_mode=BudgetMode(mode),
                status_period_s=_num(cyc, "cycle.status_period_ms", 100, 10, 10000, key="status_period_ms") / 1e3,
                align_to_objects=_get(cyc, "cycle.align_to_objects", bool, True, key="align_to_objects"),
                align_offset_s=_num(cyc, "cycle.align_offset_ms", 1.0, 0.0, period * 1e3 - budget * 1e3,
                                    key="align_offset_ms") / 1e3)


def _timeouts(data: Mapping) -> dict:
    to = _table(data, "timeouts", {"ego_state_ms", "object_list_ms", "intended_traj_ms", "sensor_latency_ms",
                                   "max_delay_ms"})
    return dict(ego_timeout_s=_num(to, "timeouts.ego_state_ms", 60, 1, 10000, key="ego_state_ms") / 1e3,
                objects_timeout_s=_num(to, "timeouts.object_list_ms", 150, 1, 10000, key="object_list_ms") / 1e3,
                traj_timeout_s=_num(to, "timeouts.intended_traj_ms", 300, 1, 10000, key="intended_traj_ms") / 1e3,
                sensor_latency_s=_num(to, "timeouts.sensor_latency_ms", 50, 0, 5000, key="sensor_latency_ms") / 1e3,
                max_delay_s=_num(to, "timeouts.max_delay_ms", 100, 1, 10000, key="max_delay_ms") / 1e3)


def _command(data: Mapping) -> CommandLaw:
    cmd = _table(data, "command", {"hold_accel", "accel_lookahead_ms", "curvature_lookahead_ms",
                                   "feedback_accel_max", "feedback_curvature_max"})
    return CommandLaw(hold_accel=_num(cmd, "command.hold_accel", -3.0, -10.0, 0.0, key="hold_accel"),
                      accel_lookahead=_num(cmd, "command.accel_lookahead_ms", 175, 0, 1000,
                                           key="accel_lookahead_ms") / 1e3,
                      curvature_lookahead=_num(cmd, "command.curvature_lookahead_ms", 125, 0, 1000,
                                               key="curvature_lookahead_ms") / 1e3,
                      feedback_accel_max=_num(cmd, "command.feedback_accel_max", 1.5, 0.0, 5.0,
                                              key="feedback_accel_max"),
                      feedback_curvature_max=_num(cmd, "command.feedback_curvature_max", 0.02, 0.0, 0.2,
                                                  key="feedback_curvature_max"))


def _zenoh(data: Mapping, base: Path | None) -> ZenohConfig:
    zt = _table(data, "zenoh", {"enabled", "listen", "connect", "queue_size", "allow_remote", "tls"})
    listen = tuple(_list(zt, "zenoh.listen", ["tcp/127.0.0.1:7447"], key="listen"))
    connect = tuple(_list(zt, "zenoh.connect", [], key="connect"))
    allow_remote = _get(zt, "zenoh.allow_remote", bool, False, key="allow_remote")
    for ep in listen + connect:
        if "/" not in ep:
            raise ConfigError(f"zenoh: endpoint {ep!r} must look like tcp/127.0.0.1:7447")
    for ep in listen:
        if not allow_remote and not is_loopback_endpoint(ep):
            raise ConfigError(f"zenoh.listen: {ep!r} is not a loopback address; diagnostics stay on the vehicle "
                              "PC unless zenoh.allow_remote = true (then prefer a tls/ endpoint)")
    tls = _zenoh_tls(zt, base, listen, connect)
    return ZenohConfig(enabled=_get(zt, "zenoh.enabled", bool, True, key="enabled"), listen=listen,
                       connect=connect, queue_size=int(_num(zt, "zenoh.queue_size", 256, 1, 100000, key="queue_size")),
                       allow_remote=allow_remote, tls_certificate=tls["certificate"],
                       tls_private_key=tls["private_key"], tls_root_ca=tls["root_ca"])


def _zenoh_tls(zt: Mapping, base: Path | None, listen: tuple, connect: tuple) -> dict[str, str]:
    tls = _table(zt, "zenoh.tls", {"certificate", "private_key", "root_ca"}, key="tls")
    files = {k: _under(base, _get(tls, f"zenoh.tls.{k}", str, "", key=k))
             for k in ("certificate", "private_key", "root_ca")}
    if any(ep.startswith("tls/") for ep in listen) and not (files["certificate"] and files["private_key"]):
        raise ConfigError("zenoh.tls: a tls/ listen endpoint needs zenoh.tls.certificate and zenoh.tls.private_key")
    if any(ep.startswith("tls/") for ep in connect) and not files["root_ca"]:
        raise ConfigError("zenoh.tls: a tls/ connect endpoint needs zenoh.tls.root_ca")
    return files


def _adoption(data: Mapping, base: Path | None) -> AdoptionConfig:
    ad = _table(data, "adoption", {"check", "scene_dir", "max_scene_files"})
    return AdoptionConfig(check=_get(ad, "adoption.check", bool, True, key="check"),
                          scene_dir=_under(base, _get(ad, "adoption.scene_dir", str, AdoptionConfig.scene_dir,
                                                      key="scene_dir")),
                          max_scene_files=int(_num(ad, "adoption.max_scene_files", 100, 0, 100000,
                                                   key="max_scene_files")))


def _secoc(data: Mapping, base: Path | None) -> SecOCConfig:
    sec_t = _table(data, "secoc", {"enabled", "key_file"})
    secoc = SecOCConfig(enabled=_get(sec_t, "secoc.enabled", bool, False, key="enabled"),
                        key_file=_under(base, _get(sec_t, "secoc.key_file", str, "", key="key_file")))
    if secoc.enabled and not secoc.key_file:
        raise ConfigError("secoc.key_file: required when secoc.enabled = true")
    return secoc


def _plausibility(data: Mapping) -> EgoPlausibility:
    pl = _table(data, "plausibility", set(_PLAUSIBILITY))
    return EgoPlausibility(**{k: _num(pl, f"plausibility.{k}", getattr(EgoPlausibility, k), lo, hi, key=k)
                              for k, (lo, hi) in _PLAUSIBILITY.items()})


def _params(data: Mapping) -> Params:
    ver = data.get("verifier", {})
    if not isinstance(ver, Mapping):
        raise ConfigError("verifier: expected a table")
    try:
        return Params.from_dict(ver)
    except ParameterError as exc:
        raise ConfigError(f"verifier.{exc}") from exc


def _record(data: Mapping, base: Path | None) -> RecordConfig:
    rt = _table(data, "record", {"path", "max_mb", "max_minutes"})
    path = _under(base, _get(rt, "record.path", str, "", key="path"))
    if path and Path(path).suffix.lower() not in FORMATS:
        raise ConfigError(f"record.path: {path!r} must end in one of {', '.join(FORMATS)} (the log format)")
    return RecordConfig(path=path, max_mb=_num(rt, "record.max_mb", 0, 0, 1e6, key="max_mb"),
                        max_minutes=_num(rt, "record.max_minutes", 0, 0, 1e6, key="max_minutes"))


def _endpoint(data: Mapping, name: str, example_port: int) -> EndpointConfig:
    t = _table(data, name, {"listen", "allow_remote"})
    listen = _get(t, f"{name}.listen", str, "", key="listen")
    allow_remote = _get(t, f"{name}.allow_remote", bool, False, key="allow_remote")
    if not listen:
        return EndpointConfig()
    host, sep, port = listen.rpartition(":")
    if not sep or not port.isdigit() or not 0 < int(port) < 65536 or not host:
        raise ConfigError(f"{name}.listen: {listen!r} is not host:port (e.g. 127.0.0.1:{example_port})")
    if not allow_remote and not is_loopback_endpoint(f"tcp/{listen}"):
        raise ConfigError(f"{name}.listen: {listen!r} is not a loopback address; it stays on the vehicle PC unless "
                          f"{name}.allow_remote = true")
    return EndpointConfig(listen=listen, allow_remote=allow_remote)


def is_loopback_endpoint(ep: str) -> bool:
    """tcp/127.0.0.1:7447, tcp/[::1]:7447, tcp/localhost:7447 (any locator protocol) are loopback."""
    import ipaddress

    addr = ep.split("/", 1)[1].split("#", 1)[0]
    host = addr.rsplit(":", 1)[0].strip("[]") if ":" in addr else addr
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _table(data, name, keys, key=None):
    t = data.get(key or name, {})
    if not isinstance(t, Mapping):
        raise ConfigError(f"{name}: expected a table")
    unknown = set(t) - keys
    if unknown:
        raise ConfigError(f"{name}: unknown key(s): {', '.join(sorted(unknown))}")
    return t


def _get(t, where, typ, default, key=None):
    v = t.get(key or where, default)
    if not isinstance(v, typ) or (typ is not bool and isinstance(v, bool)):
        raise ConfigError(f"{where}: expected {typ.__name__}, got {v!r}")
    return v


def _num(t, where, default, lo, hi, key=None):
    v = t.get(key or where, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{where}: expected a number, got {v!r}")
    if not (lo <= v <= hi):
        raise ConfigError(f"{where}: {v} outside [{lo}, {hi}]")
    return float(v)


def _list(t, where, default, key=None):
    v = t.get(key or where, default)
    if not isinstance(v, list) or not all(isinstance(x, str) for x in v):
        raise ConfigError(f"{where}: expected a list of strings")
    return v

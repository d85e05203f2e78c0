"""``fsgw run``: the gateway as a long-running service (bus from the config, Zenoh diagnostics, the
Prometheus endpoint, the Foxglove live view, sd_notify, clean shutdown on SIGTERM within a second)."""

from __future__ import annotations

import logging
import threading
import time

import can

from verifier import RoadMap, Verifier

from .app import Gateway
from .runtime import realtime_tuning, stop_on_signals
from .codec import Codec, receive_filters
from .config import Config, ConfigError
from .resources import road_map
from .diagnostics import Diagnostics
from .metrics import GatewayMetrics
from .notify import Notifier
from .record import RecordingBus, RotatingRecorder
from .taps import QueuedTap, fan_out

log = logging.getLogger("fsgw")


def open_bus(cfg: Config) -> can.BusABC:
    """The configured bus; on SocketCAN with kernel filters for the DBC's IDs (the inputs, the freshness
    syncs and the gateway's own, for TX_CONFLICT), so foreign frames never reach this process. Error frames
    pass (python-can sets the error filter apart). Software filters are not used on other interfaces: a
    ``recv(timeout=0)`` that meets a filtered-out frame returns None with frames still queued."""
    kw = dict(interface=cfg.can.interface, channel=cfg.can.channel, receive_own_messages=False,
              ignore_config=True)
    if cfg.can.interface == "socketcan":
        kw["fd"] = cfg.can.fd
        kw["can_filters"] = receive_filters(Codec())
    return can.Bus(**kw)


def run_service(cfg: Config, stop: threading.Event | None = None, bus: can.BusABC | None = None,
                road: RoadMap | None = None) -> int:
    """The gateway as a service until ``stop`` (or SIGTERM/SIGINT): ``road`` is the configured map if the
    caller has loaded it already."""
    stop = stop or threading.Event()
    road = road or road_map(cfg)
    notifier = Notifier()
    view = _foxglove(cfg, road)
    diag = Diagnostics(cfg.vehicle_id, cfg.zenoh, road=road) if cfg.zenoh.enabled else None
    if diag is not None:
        diag.start()
    own_bus = bus is None
    recorder = recorder_for(cfg)
    bus = recorded(bus or open_bus(cfg), recorder)
    gw = Gateway(bus, cfg, verifier=Verifier(road, cfg.params), diagnostics=fan_out(diag and diag.publish, view),
                 watchdog=_watchdog(notifier),
                 bus_factory=(lambda: recorded(open_bus(cfg), recorder)) if own_bus else None)
    metrics = None
    try:
        metrics = _metrics(cfg, gw)
        realtime_tuning()
        gw.start_receiver()
        stop_on_signals(stop, first=_announce_stop(notifier))
        notifier.ready(f"running on {cfg.can.interface}:{cfg.can.channel}, map {cfg.map_path}")
        log.info("fsgw running: vehicle %s, %s:%s, period %.0f ms, budget %.0f ms", cfg.vehicle_id,
                 cfg.can.interface, cfg.can.channel, cfg.period_s * 1e3, cfg.budget_s * 1e3)
        # a cycle that raises is logged and the loop goes on; it sends no WATCHDOG=1, so a persistent
        # failure lets systemd's watchdog restart the service
        gw.run(stop, keep_going=True, after_cycle=_after_cycle(gw, notifier, metrics))
    finally:
        notifier.stopping()
        gw.close()
        if metrics is not None:
            metrics.stop()
        if view is not None:
            view.close()
            view.fn.close()
        if diag is not None:
            diag.stop(0.5)
        try:
            gw.link.bus.shutdown()
        except Exception:  # noqa: BLE001
            pass
        if recorder is not None:
            recorder.stop()
    return 0


def _watchdog(notifier: Notifier):
    """WATCHDOG=1 from the control loop, only when a cycle completed, at most every half interval."""
    ping_every = notifier.watchdog_interval() or 0.5
    last_ping = [0.0]

    def ping() -> None:
        t = time.monotonic()
        if t - last_ping[0] >= min(ping_every, 1.0):
            last_ping[0] = t
            notifier.watchdog()

    return ping


def _metrics(cfg: Config, gw: Gateway) -> GatewayMetrics | None:
    """The ``[metrics]`` endpoint, serving, or None when it is off."""
    if not cfg.metrics.listen:
        return None
    try:
        metrics = GatewayMetrics(gw)
    except ImportError as exc:
        raise ConfigError("metrics.listen needs prometheus-client: pip install 'fsgw[metrics]'") from exc
    try:
        metrics.serve(*cfg.metrics.host_port)
    except OSError as exc:
        raise ConfigError(f"metrics.listen: cannot listen on {cfg.metrics.listen} ({exc.strerror})") from exc
    return metrics


def _foxglove(cfg: Config, road: RoadMap) -> QueuedTap | None:
    """The ``[foxglove]`` live view, serving on its own thread, or None when it is off."""
    if not cfg.foxglove.listen:
        return None
    try:
        from .foxglove_view import FoxgloveView
    except ImportError as exc:
        raise ConfigError("foxglove.listen needs foxglove-sdk: pip install 'fsgw[foxglove]'") from exc
    try:
        view = FoxgloveView(road, cfg.params.vehicle, listen=cfg.foxglove.host_port)
    except (OSError, RuntimeError) as exc:
        raise ConfigError(f"foxglove.listen: cannot listen on {cfg.foxglove.listen} ({exc})") from exc
    log.info("Foxglove live view on ws://%s:%d", cfg.foxglove.host_port[0], view.port)
    return QueuedTap(view, name="fsgw-foxglove")


def _after_cycle(gw: Gateway, notifier: Notifier, metrics: GatewayMetrics | None):
    """What follows every cycle: the metrics, and systemd's status line."""
    status = _status_line(gw, notifier)
    if metrics is None:
        return status

    def after(now: float) -> None:
        metrics.observe()
        status(now)

    return after


def _status_line(gw: Gateway, notifier: Notifier):
    """systemd's STATUS= line with the counters, every 5 s."""
    status_t = [0.0]

    def status(now: float) -> None:
        if now - status_t[0] >= 5.0:
            status_t[0] = now
            s = gw.stats
            notifier.status(f"cycles {s.cycles}, verified {s.verified}/{s.verifications}, "
                            f"deadline misses {s.deadline_misses}, interventions {s.interventions}, "
                            f"cycle errors {s.cycle_errors}")

    return status


def _announce_stop(notifier: Notifier):
    """What a stop signal logs and tells systemd before the loop ends."""
    def announce(signum: int) -> None:
        log.info("signal %d: stopping", signum)
        notifier.stopping()

    return announce


def recorder_for(cfg: Config) -> RotatingRecorder | None:
    """The ``[record]`` key's recorder, or None when it is off."""
    r = cfg.record
    if not r.path:
        return None
    log.info("recording the CAN traffic to %s", r.path)
    return RotatingRecorder(r.path, max_bytes=int(r.max_mb * 1e6), max_seconds=r.max_minutes * 60.0)


def recorded(bus: can.BusABC, recorder: RotatingRecorder | None) -> can.BusABC:
    return bus if recorder is None else RecordingBus(bus, recorder)

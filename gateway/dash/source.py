"""The Zenoh side of the viewers: subscribe to ``fsgw/**`` and the liveliness tokens, feed a FleetStore.

Peer mode, multicast scouting off, explicit endpoints (the gateway's listen endpoints); the viewer only
subscribes: it publishes nothing and declares no queryable.
"""

from __future__ import annotations

import logging

from .store import FleetStore

log = logging.getLogger("fsgw.dash")


def viewer_config(connect: list[str], listen: list[str] | None = None, root_ca: str | None = None):
    """The gateway's own session settings (peer, no scouting, explicit endpoints), for a viewer;
    ``root_ca``: the CA that tls/ gateways' certificates must chain to."""
    from gateway.config import ZenohConfig
    from gateway.diagnostics import zenoh_config

    return zenoh_config(ZenohConfig(True, tuple(listen or ()), tuple(connect), tls_root_ca=root_ca or ""))


class ZenohSource:
    """Owns the viewer's Zenoh session; samples go to ``store`` from Zenoh's callback threads."""

    def __init__(self, store: FleetStore, connect: list[str], listen: list[str] | None = None,
                 prefix: str = "fsgw", root_ca: str | None = None) -> None:
        self.store = store
        self.root_ca = root_ca
        self.connect = connect
        self.listen = listen
        self.prefix = prefix
        self.session = None
        self._subs: list = []

    def start(self) -> None:
        import zenoh

        self.session = zenoh.open(viewer_config(self.connect, self.listen, self.root_ca))
        store = self.store

        def on_sample(sample) -> None:
            try:
                store.ingest(str(sample.key_expr), sample.payload.to_bytes())
            except Exception:  # noqa: BLE001 - never let a sample kill Zenoh's callback thread
                store.counters["malformed"] += 1

        def on_alive(sample) -> None:
            store.liveliness(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

        self._subs.append(self.session.declare_subscriber(f"{self.prefix}/**", on_sample))
        self._subs.append(self.session.liveliness().declare_subscriber(f"{self.prefix}/*/alive", on_alive,
                                                                       history=True))

    def close(self) -> None:
        for s in self._subs:
            try:
                s.undeclare()
            except Exception:  # noqa: BLE001
                pass
        if self.session is not None:
            try:
                self.session.close()
            except Exception:  # noqa: BLE001
                pass

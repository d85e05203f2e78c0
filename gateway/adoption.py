"""The last check before a verified trajectory is adopted: the independent check (gateway/independent.py:
the executed footprints against the full occupancy), and the scene of a refusal written for
``fsgw replay-scene``."""

from __future__ import annotations

import logging
import time

from verifier import Scene, Verdict, Verifier

from . import scenes
from .config import Config
from .independent import IndependentCheck

log = logging.getLogger("fsgw")


class AdoptionCheck:
    """The independent check of the gateway's verifier (off with ``adoption.check = false``)."""

    def __init__(self, verifier: Verifier, config: Config) -> None:
        self.verifier = verifier
        self.cfg = config
        self.check = IndependentCheck(verifier.road, config.params) if config.adoption.check else None

    def refusal(self, scene: Scene, verdict: Verdict, stages: dict) -> str | None:
        """None if the verified trajectory passes, else why not (an error in the log, the scene written);
        its times go into ``stages``."""
        if self.check is None:
            return None
        t, c = time.perf_counter(), time.thread_time()
        occ, route = self.verifier.full_occupancy(), self.verifier.last_route
        try:
            found = (self.check.check(verdict.trajectory, occ, route.frame, scene)
                     if occ is not None and route is not None else "the verifier left no occupancy to check against")
        except Exception as exc:  # noqa: BLE001 - a check that cannot run refuses
            found = f"the independent check failed: {exc!r}"
        stages["independent_check"] = (time.perf_counter() - t) * 1e3
        stages["independent_check_cpu"] = (time.thread_time() - c) * 1e3
        if found is None:
            return None
        why = found if isinstance(found, str) else found.describe()
        path = self._store_scene(scene, verdict, why)
        log.error("verified trajectory not adopted: %s (scene: %s)", why, path or "not written")
        return why

    def _store_scene(self, scene: Scene, verdict: Verdict, why: str) -> str | None:
        try:
            record = scenes.scene_record(scene, self.verifier.road, self.cfg.params, verdict.trajectory, why)
            path = scenes.write_scene(self.cfg.adoption.scene_dir, record, self.cfg.adoption.max_scene_files)
        except (OSError, ValueError, TypeError) as exc:
            log.error("cannot write the refused scene to %s: %s", self.cfg.adoption.scene_dir, exc)
            return None
        return None if path is None else str(path)

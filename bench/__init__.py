

def write_json(path, doc) -> None:
    """Write a benchmark's result (``--json PATH``), creating the directory."""
    import json
    from pathlib import Path

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2))


class StepTimer:
    """``run_scenario(on_gateway=timer)``: wraps the gateway's ``step`` to record each cycle's main-thread
    CPU time [ms] in ``cpu_ms``; ``gateway`` is the wrapped gateway."""

    def __init__(self) -> None:
        self.cpu_ms: list[float] = []
        self.gateway = None

    def __call__(self, gw) -> None:
        import time

        step = gw.step

        def timed(now=None):
            c0 = time.thread_time()
            cmd = step(now)
            self.cpu_ms.append((time.thread_time() - c0) * 1e3)
            return cmd
        gw.step = timed
        self.gateway = gw

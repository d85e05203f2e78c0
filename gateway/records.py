"""What the gateway counts and what it reports per cycle (the diagnostics tap gets copies, nothing else)."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field


@dataclass
class Stats:
    cycles: int = 0
    deadline_misses: int = 0
    budget_exhausted: int = 0      # verifications whose search stopped early on the budget (on time)
    interventions: int = 0
    verifications: int = 0
    verified: int = 0
    rejected: Counter = field(default_factory=Counter)
    frames: int = 0
    cycle_errors: int = 0          # cycles that raised (Gateway.run with keep_going: logged, loop goes on)
    inconsistent: int = 0          # verified trajectories the independent check refused


@dataclass
class CycleRecord:
    """What one cycle did."""

    cycle: int
    t: float
    mode: str
    verdict: str
    reason: str
    time_to_react: float
    traj_id: int
    faults: list[str]
    stages_ms: dict
    cycle_ms: float
    input_age_ms: dict
    adopted: bool = False
    ego: dict | None = None           # x, y, yaw, v of the latest valid ego state (map frame)
    budget_ms: float = float("nan")
    command_ms: float = float("nan")  # cycle start -> GatewayCommand sent (the command goes out first)

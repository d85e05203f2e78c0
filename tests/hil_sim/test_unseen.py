"""The road beyond the sensor range may hold a stopped car: the verified trajectory never runs towards what
the sensors cannot see (ObjectListHeader.SensorRange; verifier.unseen)."""

import pytest

from hil_sim.runner import run_scenario
from hil_sim.scenario import parse_scenario

EGO_S, SPEED = 20.0, 15.0
FRONT = 3.75                      # rear axle -> front bumper of the simulated ego


def stopped_car_beyond(range_m: float, declared: float | None = None, silent_after: float = 1e9,
                       beyond: float = 0.7, urban: bool = False):
    """A planner that keeps 15 m/s towards cars standing ``beyond`` metres beyond the sensor range at the
    start, in both lanes and on the shoulder (the end of a jam: no way round)."""
    car_x = EGO_S + range_m + beyond + 1.0                   # its rear (length 2 m) beyond the range
    sensor = {"range": range_m}
    if declared is not None:
        sensor["declared_range"] = declared
    ys = (-1.75,) if urban else (0.0, 3.5, -3.5)            # the ego's lane on the urban road: one each way
    return parse_scenario({
        "name": f"unseen-{range_m:.0f}", "map": "urban_crossing" if urban else "straight_2lane_shoulder",
        "duration": range_m / SPEED + 6.0, "ego": {"lane": "east_in" if urban else "right", "s": EGO_S, "v": SPEED},
        "planner": {"kind": "malicious", "a_range": [0.0, 0.0], "kappa": 0.0, "hold": 1000.0,
                    "silent_after": silent_after},
        "sensor": sensor,
        "agents": [{"type": "static", "id": i + 1, "x": car_x, "y": y, "length": 2.0, "width": 2.0}
                   for i, y in enumerate(ys)],
    })


@pytest.mark.parametrize("range_m", [40.0, 70.0, 100.0, 150.0])
@pytest.mark.parametrize("outage", [False, True])
def test_a_stopped_car_just_beyond_the_sensor_range_is_never_hit(range_m, outage):
    """With the planner going on, and with the planner silent from 0.3 s on, before the cars are seen: then
    the vehicle executes the last trajectory verified without them to its end."""
    beyond = 8.0 if outage else 0.7
    r = run_scenario(stopped_car_beyond(range_m, silent_after=0.3 if outage else 1e9, beyond=beyond))
    assert not r.collision, r.collided_with
    assert r.final["v"] < 0.1 and r.final["x"] + FRONT < EGO_S + range_m + beyond


def test_a_perception_that_claims_more_range_than_it_has_is_what_hits_them():
    """The control: the same sensor declaring 1000 m. The last trajectory verified before the planner's
    outage runs at speed past the real range, towards the unseen cars."""
    r = run_scenario(stopped_car_beyond(100.0, declared=1000.0, silent_after=0.3, beyond=8.0))
    assert r.collision


@pytest.mark.parametrize("range_m", [40.0, 100.0, 150.0])
def test_on_the_urban_road_too(range_m):
    """The paper's static-obstacle road (one lane each way, a crossing at x = 100 m)."""
    r = run_scenario(stopped_car_beyond(range_m, urban=True))
    assert not r.collision, r.collided_with
    assert r.final["v"] < 0.1 and r.final["x"] + FRONT < EGO_S + range_m + 0.7

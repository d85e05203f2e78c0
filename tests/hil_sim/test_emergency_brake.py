"""A faster car overtakes, cuts in ahead and brakes: the planner's emergency brake is verified as the vehicle
will execute it (its actuators' lags from the measured state) within one cycle, never refused because its
braking begins now, and there is no collision."""

import dataclasses

import pytest

from hil_sim.runner import run_scenario
from hil_sim.scenario import load_scenario


def on_the_curve(sc):
    """The same manoeuvre on the curved three-lane road: the ego in the middle lane, the car from the left."""
    agent = dict(sc.agents[0], lane="lane2", target="lane1", s=60.0)
    return dataclasses.replace(sc, map="curved_3lane", ego=dict(sc.ego, lane="lane1", s=70.0), agents=[agent])


@pytest.mark.parametrize("where", [lambda sc: sc, on_the_curve], ids=["straight", "curved"])
def test_the_planners_emergency_brake_is_verified_within_one_cycle(where):
    seen = []

    def on_cycle(gw, t, cmd):
        it = gw.inputs.intended
        if it is None:
            return
        seen.append((t, float(it.items[0].signals["LonAccel"]), int(it.header.signals["TrajId"]),
                     gw.active.traj_id if gw.active else None, float(gw.inputs.ego.signals["LonAccel"])))

    r = run_scenario(where(load_scenario("overtaking-cut-in")), on_cycle=on_cycle)
    assert not r.collision, r.collided_with
    first = next(i for i, s in enumerate(seen) if s[1] <= -5.0)            # the planner brakes hard
    t_brake, _, traj_id, _, measured = seen[first]
    assert measured > -2.0                     # while the vehicle is not braking yet (the lag)
    adopted = [s for s in seen[first:first + 2] if s[3] is not None and s[3] >= traj_id]
    assert adopted, f"the braking trajectory {traj_id} sent at {t_brake:.2f} s was not verified within a cycle"

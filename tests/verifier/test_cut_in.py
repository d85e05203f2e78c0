"""Rule 2 on a trajectory (verifier/cut_in.py): which cut-in rows a legal changer may occupy where the ego is."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from verifier.cut_in import SUBSTEPS, CutInRule, CutIns, violations

RULE = CutInRule(reaction=0.5, a_ego=8.0, a_other=8.0)
DT, K = 0.1, 30


class Occ(SimpleNamespace):
    def __len__(self) -> int:
        return len(self.step)


def occupancy(s_lo, width: float = 60.0, v_hi: float = 25.0) -> Occ:
    """One changer's cut-in row per interval k < K, least s ``s_lo[k]``."""
    s_lo = np.asarray(s_lo, dtype=float)
    n = len(s_lo)
    return Occ(cut_in=np.ones(n, dtype=bool), step=np.arange(n), obs=np.zeros(n, dtype=np.int64), s_lo=s_lo,
               s_hi=s_lo + width, v_hi=np.full(n, v_hi))


def cruising(v: float = 20.0):
    t = np.arange(K + 1) * DT
    return 10.0 + v * t, np.full(K + 1, v)


def test_a_changer_that_can_be_where_the_ego_goes_is_met_after_the_reaction_time():
    front, v = cruising()
    active = CutIns(occupancy(np.zeros(K)), RULE).active(front, v, DT, a_up=0.0)
    first = int(np.argmax(active))
    assert active.any() and active[first:].all()
    # at 20 m/s against a changer entering at its worst speed, not before the reaction time has passed
    assert first * DT >= RULE.reaction - DT


def test_a_changer_that_cannot_be_that_far_back_is_never_met():
    """Its least position stays 1 m ahead of the ego's front: the envelope of legal cut-ins is passed, but no
    changer can physically be there, so no row is active."""
    front, v = cruising()
    ahead = front[:K] + 20.0 * DT + 1.0                  # ahead of the front at the interval's end
    br = violations(RULE, front, v, DT, None, 0.0)
    assert br.after[0].any()                             # the rule alone would be breached ...
    active = CutIns(occupancy(ahead), RULE).active(front, v, DT, a_up=0.0)
    assert not active.any()                              # ... where no changer can be


def test_standing_still_meets_no_changer():
    front = np.full(K + 1, 50.0)
    active = CutIns(occupancy(np.zeros(K)), RULE).active(front, np.zeros(K + 1), DT, a_up=0.0, tail=0.0)
    assert not active.any()


@pytest.mark.parametrize("tail", [None, 40.0])
def test_the_tail_after_the_horizon_is_judged_on_the_last_interval(tail):
    front, v = cruising()
    far = np.full(K, 1e6)                                # nowhere near within the horizon ...
    far[-1] = front[-1] + 5.0                            # ... but just ahead of the last front
    active = CutIns(occupancy(far, width=1e6), RULE).active(front, v, DT, a_up=0.0, tail=tail)
    assert active[-1] == (tail is not None) and not active[:-1].any()


def test_envelope_grid_has_substeps_per_step():
    front, v = cruising()
    br = violations(RULE, front, v, DT, None, 0.0)
    assert br.after.shape == (K * SUBSTEPS + 1, K * SUBSTEPS + 1)
    # entering later only narrows what can be met
    assert (br.after[1:] <= br.after[:-1]).all()

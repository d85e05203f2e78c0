"""Write docs/ASSUMPTIONS.md: the contract of verifier/assumptions.py as a document (its table generated)."""

from __future__ import annotations

from pathlib import Path

from verifier.assumptions import contract_table

HEAD = """# The assumptions about other road users

The verifier's guarantee holds for every behaviour of the other road users that keeps these rules: each
occupancy it predicts is the set of all such behaviours (legal behaviour per the Vienna Convention, as in
SPOT and Pek & Althoff's T-RO 2021 paper). The table is generated from `verifier/assumptions.py`
(`python scripts/make_assumptions_doc.py`); the simulator judges its true traffic against exactly these
rules (`hil_sim/contract.py`), and the replay study judges recorded traffic by them too, so that every
collision or overlap is either the ego's or another road user's, with the rule it broke.

"""

TAIL = """

## Responsibility

- A collision with a road user that kept every rule is the ego's: the verifier must never allow one.
- A road user that breaks a rule is responsible for what follows from it. The verifier drops the broken
  rule for that road user where the prediction can (the column "what counts as a violation"), and it
  still plans the best braking reaction it can find; it does not guarantee to avoid a collision then.
- Rule 2 ("a lane change into the ego's lane leaves the ego its safe distance") is judged when the
  changer's footprint first reaches the ego's lane, with the ego's speed then and its own: `eq. 4` of the
  paper with the ego's reaction time `prediction.cut_in_reaction_time` and its hardest braking.
- "The ego's lane" in these rules is every lane the ego is in: the lane of its reference point and every
  lane its footprint reaches into (the verifier adds the lanes of the route it verifies). A vehicle
  ahead of the ego in such a lane is the ego's leader, not a changer: it may move anywhere its lanes allow,
  also into the lane the ego is changing to. A vehicle wholly behind the ego in such a lane is its
  follower there, also in the next lane when the ego's side is over the line: it does not drive into the
  ego's part in its lane, and it gets ahead of the ego only by rule 2.
- The verifier does not judge the ego's own lane changes: it verifies that the intended trajectory and the
  fail-safe keep clear of every legal behaviour; a follower is trusted to keep its distance also when the
  ego has just moved in front of it.
"""


def main() -> None:
    out = Path(__file__).resolve().parents[1] / "docs" / "ASSUMPTIONS.md"
    out.write_text(HEAD + contract_table() + "\n" + TAIL)
    print(f"wrote {out}")


if __name__ == "__main__":
    main()

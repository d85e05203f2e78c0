"""opendbc-style sweep: frames on every 11-bit ID with random payloads never change what the gateway
commands (its own IDs from another node are TX_CONFLICT, tested in test_gateway)."""

from __future__ import annotations

import random

import can
from cantools.autosar import compute_profile2_crc

from .harness import Loop


def test_random_frames_on_every_id_never_change_the_command():
    lp = Loop(accel=0.3)
    lp.run(12)                                               # verified, NOMINAL, steady
    assert lp.commands[-1]["Mode"] == 1
    gw = lp.gw
    rng = random.Random(2026)
    own = gw.tx.own_ids
    inputs = {lp.codec.by_name[n].frame_id: lp.codec.by_name[n] for n in
              ("EgoState", "ObjectListHeader", "ObjectData", "IntendedTrajHeader", "IntendedTrajPoint")}
    frames = []
    for fid in range(0x800):
        if fid in own:
            continue
        for _ in range(4):
            n = rng.choice([0, 1, 8, 12, 16, 24, 32, 48, 64])
            data = bytes(rng.getrandbits(8) for _ in range(n))
            m = inputs.get(fid)
            if m is not None and len(data) == m.length and \
                    compute_profile2_crc(data, lp.codec.data_id[m.name]) == data[0]:
                continue           # an 8-bit CRC passes 1 random payload in 256: that one is not "random"
            frames.append(can.Message(arbitration_id=fid, data=data, is_fd=True, is_extended_id=False))
    rng.shuffle(frames)
    # 1) straight into the receive path: no accepted state changes
    state = (gw.inputs.ego, gw.inputs.objects, gw.inputs.intended, {k: (s.last_counter, s.score, s.invalid, s.last)
                                               for k, s in gw.inputs.rx.items()})
    for f in frames:
        gw.inputs.on_frame(f, lp.t)
    after = (gw.inputs.ego, gw.inputs.objects, gw.inputs.intended, {k: (s.last_counter, s.score, s.invalid, s.last)
                                               for k, s in gw.inputs.rx.items()})
    assert after[0] is state[0] and after[1] is state[1] and after[2] is state[2]
    assert after[3] == state[3]
    rejected = sum(gw.stats.rejected.values())
    assert rejected >= len(frames)
    # 2) closed loop over the bus: the same frames spread over 20 cycles, the command stays what a loop
    #    without them commands (NOMINAL, same trajectory id progression, no TX stop)
    chunk = len(frames) // 20 + 1
    for i in range(20):
        out = lp.cycle(inject=frames[i * chunk:(i + 1) * chunk])
        assert out is not None and out["Mode"] == 1, out
    faults = gw.faults(lp.t)
    assert not faults & faults.__class__.TX_CONFLICT
    assert not faults & (faults.__class__.EGO_STALE | faults.__class__.OBJECTS_STALE | faults.__class__.TRAJ_STALE)
    print(f"{len(frames)} random frames on {0x800 - len(own)} IDs: rejected {dict(gw.stats.rejected)}")
    lp.close()

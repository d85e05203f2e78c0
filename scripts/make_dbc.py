"""Writes gateway/fsgw.dbc from the table below (the product's CAN contract).

Every message: CAN FD, 11-bit ID, little-endian signals; byte 0 `CRC` (AUTOSAR E2E profile 2, CRC-8 over
bytes 1.. plus the message's DataID), byte 1 low nibble `Counter`; the last 5 bytes the SecOC trailer
(`SecOCFreshness`, `SecOCMAC`: gateway/secoc.py). The length is the shortest CAN FD length that holds the
signals and the trailer. Run once; the DBC is committed.
"""

from __future__ import annotations

from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "gateway" / "fsgw.dbc"

# name, bits, signed, scale, minimum, maximum, unit, comment
TS = ("TimestampMs", 32, False, 1, 0, 4294967295, "ms", "sender's monotonic clock")
POS = lambda n: (n, 32, True, 0.001, -2000000, 2000000, "m", f"{n[-1]} in the map frame (ENU)")  # noqa: E731
YAW = ("Yaw", 16, True, 0.0001, -3.2767, 3.2767, "rad", "heading, counter-clockwise from +x, in [-pi, pi]")
SPEED = ("Speed", 16, True, 0.01, -100, 100, "m/s", "speed along the heading")
ACC = ("LonAccel", 16, True, 0.001, -20, 20, "m/s^2", "longitudinal acceleration")
CURV = ("Curvature", 16, True, 0.00001, -0.3, 0.3, "1/m", "path curvature, positive to the left")

FD_LENGTHS = (8, 12, 16, 20, 24, 32, 48, 64)
TRAILER_BYTES = 5
NODES = ("VEHICLE", "PERCEPTION", "PLANNER", "FSGW")

MESSAGES = [
    ("FreshnessSync", 0x0F0, 0, "*", 0x10, 1000,
     "A node's full SecOC freshness value: sent first and then every second by every node (gateway/secoc.py).",
     [("Node", 8, False, 1, 0, 3, "", "the node whose value this is (its key signs this frame)"),
      ("SyncFreshness", 53, False, 1, 0, 9007199254740991, "", "the node's next freshness value")]),
    # name, id, dlc, sender, data_id, cycle ms, comment, signals
    ("EgoState", 0x100, 24, "VEHICLE", 0x11, 20, "Ego vehicle state (rear axle), 50 Hz.",
     [TS, POS("PosX"), POS("PosY"), YAW, SPEED, ACC,
      ("YawRate", 16, True, 0.0001, -3.2767, 3.2767, "rad/s", "yaw rate"), CURV]),
    ("ObjectListHeader", 0x110, 12, "PERCEPTION", 0x12, 50,
     "Start of an object list (20 Hz); NumObjects ObjectData frames with the same ListId follow.",
     [TS, ("ListId", 16, False, 1, 0, 65535, "", "increments per list"),
      ("NumObjects", 8, False, 1, 0, 64, "", "number of ObjectData frames of this list"),
      ("SensorRange", 16, False, 0.1, 0, 1000, "m",
       "the list holds every object with any part within this distance of the ego's reference point at the "
       "list's TimestampMs; beyond it the road may hold any road user")]),
    ("ObjectData", 0x111, 32, "PERCEPTION", 0x13, 0, "One tracked object of the list ListId.",
     [("ListId", 16, False, 1, 0, 65535, "", "list this object belongs to"),
      ("ObjIndex", 8, False, 1, 0, 63, "", "0 .. NumObjects-1"),
      ("ObjId", 16, False, 1, 0, 65535, "", "stable track id"),
      ("ObjClass", 8, False, 1, 0, 6, "", "object class"),
      POS("PosX"), POS("PosY"), YAW, SPEED, ACC,
      ("Length", 16, False, 0.01, 0, 50, "m", "bounding box length"),
      ("Width", 16, False, 0.01, 0, 10, "m", "bounding box width")]),
    ("IntendedTrajHeader", 0x120, 12, "PLANNER", 0x14, 100,
     "Start of the planner's intended trajectory (10 Hz); NumPoints IntendedTrajPoint frames follow.",
     [("TimestampMs", 32, False, 1, 0, 4294967295, "ms", "time of point 0, sender's monotonic clock"),
      ("TrajId", 16, False, 1, 0, 65535, "", "increments per trajectory"),
      ("NumPoints", 8, False, 1, 2, 100, "", "number of points"),
      ("DtMs", 16, False, 1, 10, 1000, "ms", "time between points")]),
    ("IntendedTrajPoint", 0x121, 24, "PLANNER", 0x15, 0, "One point of the intended trajectory TrajId.",
     [("TrajId", 16, False, 1, 0, 65535, "", "trajectory this point belongs to"),
      ("PointIndex", 8, False, 1, 0, 99, "", "0 .. NumPoints-1"),
      POS("PosX"), POS("PosY"), YAW, SPEED, ACC, CURV]),
    ("GatewayCommand", 0x200, 16, "FSGW", 0x21, 50, "What the vehicle executes, every gateway cycle.",
     [TS, ("Mode", 8, False, 1, 0, 2, "", "what is being executed"),
      ("TrajId", 16, False, 1, 0, 65535, "", "the verified trajectory being executed"),
      ("AccelRequest", 16, True, 0.001, -20, 20, "m/s^2", "longitudinal acceleration request"),
      ("CurvatureRequest", 16, True, 0.00001, -0.3, 0.3, "1/m", "curvature request")]),
    ("VerifiedTrajHeader", 0x210, 16, "FSGW", 0x22, 0,
     "Sent when a new verified trajectory is adopted; NumPoints VerifiedTrajPoint frames follow.",
     [TS, ("TrajId", 16, False, 1, 0, 65535, "", "id of the verified trajectory (the intended TrajId)"),
      ("NumPoints", 8, False, 1, 2, 255, "", "number of points"),
      ("DtMs", 16, False, 1, 10, 1000, "ms", "time between points"),
      ("FailSafeStartIndex", 8, False, 1, 0, 254, "", "first point of the fail-safe part"),
      ("Verdict", 8, False, 1, 0, 1, "", "how it was obtained")]),
    ("VerifiedTrajPoint", 0x211, 24, "FSGW", 0x23, 0, "One point of the verified trajectory TrajId.",
     [("TrajId", 16, False, 1, 0, 65535, "", "trajectory this point belongs to"),
      ("PointIndex", 8, False, 1, 0, 254, "", "0 .. NumPoints-1"),
      POS("PosX"), POS("PosY"), YAW, SPEED, ACC, CURV]),
    ("GatewayStatus", 0x220, 20, "FSGW", 0x24, 100, "Gateway health, 10 Hz.",
     [("State", 8, False, 1, 0, 3, "", "gateway state"),
      ("FaultFlags", 16, False, 1, 0, 8191, "",
       "bit field: 0 EGO_STALE, 1 OBJECTS_STALE, 2 TRAJ_STALE, 3 E2E_ERROR, 4 RANGE_ERROR, 5 DEADLINE_MISS, "
       "6 SOLVER_FAILURE, 7 BUS_ERROR, 8 TX_CONFLICT, 9 VERIFIER_INCONSISTENT, 10 CLOCK_JUMP, 11 EGO_IMPLAUSIBLE, "
       "12 AUTH_ERROR"),
      ("CycleTimeUs", 32, False, 1, 0, 4294967295, "us", "compute time of the last cycle"),
      ("DeadlineMisses", 32, False, 1, 0, 4294967295, "", "cycles whose verification missed the budget"),
      ("Interventions", 32, False, 1, 0, 4294967295, "", "cycles that switched to a fail-safe part")]),
]

CHOICES = {
    ("ObjectData", "ObjClass"): ["UNKNOWN", "CAR", "TRUCK", "MOTORCYCLE", "BICYCLE", "PEDESTRIAN", "STATIC"],
    ("GatewayCommand", "Mode"): ["STANDSTILL", "NOMINAL", "FAILSAFE"],
    ("VerifiedTrajHeader", "Verdict"): ["VERIFIED", "FAILSAFE_CONTINUED"],
    ("GatewayStatus", "State"): ["STARTING", "RUNNING", "DEGRADED", "FAULT"],
    ("FreshnessSync", "Node"): list(NODES),
}


def fmt(x: float) -> str:
    return repr(int(x)) if float(x).is_integer() else repr(float(x))


def main() -> None:
    lines = ['VERSION "fsgw-1"', "", "NS_ :", "\tCM_", "\tBA_DEF_", "\tBA_", "\tVAL_", "\tBA_DEF_DEF_", "",
             "BS_:", "", "BU_: FSGW VEHICLE PLANNER PERCEPTION", ""]
    comments, attrs, vals, txs = [], [], [], []
    for name, mid, dlc, sender, data_id, cycle, comment, signals in MESSAGES:
        receivers = "VEHICLE" if sender == "FSGW" else ("FSGW" if sender != "*" else ",".join(NODES))
        bits = 16 + sum(sig[1] for sig in signals)
        dlc = min(n for n in FD_LENGTHS if n >= -(-bits // 8) + TRAILER_BYTES)
        lines.append(f"BO_ {mid} {name}: {dlc} {'Vector__XXX' if sender == '*' else sender}")
        lines.append(f' SG_ CRC : 0|8@1+ (1,0) [0|255] "" {receivers}')
        lines.append(f' SG_ Counter : 8|4@1+ (1,0) [0|15] "" {receivers}')
        bit = 16
        for sig, bits, signed, scale, lo, hi, unit, sc in signals:
            lines.append(f' SG_ {sig} : {bit}|{bits}@1{"-" if signed else "+"} ({fmt(scale)},0) '
                         f'[{fmt(lo)}|{fmt(hi)}] "{unit}" {receivers}')
            comments.append(f'CM_ SG_ {mid} {sig} "{sc}";')
            bit += bits
        trailer = 8 * (dlc - TRAILER_BYTES)
        lines.append(f' SG_ SecOCFreshness : {trailer}|8@1+ (1,0) [0|255] "" {receivers}')
        lines.append(f' SG_ SecOCMAC : {trailer + 8}|32@1+ (1,0) [0|4294967295] "" {receivers}')
        comments.append(f'CM_ SG_ {mid} SecOCFreshness "low byte of the sender\'s SecOC freshness value";')
        comments.append(f'CM_ SG_ {mid} SecOCMAC "AES-128-CMAC truncated to 32 bits over DataID, bytes 1 .. '
                        f'{dlc - TRAILER_BYTES - 1} and the full freshness value";')
        if sender == "*":
            txs.append(f"BO_TX_BU_ {mid} : {','.join(NODES)};")
        lines.append("")
        comments.append(f'CM_ BO_ {mid} "{comment} E2E profile 2: CRC byte 0, Counter byte 1 low nibble, '
                        f'DataID {data_id}.";')
        comments.append(f'CM_ SG_ {mid} CRC "AUTOSAR E2E profile 2 CRC-8 over bytes 1.. and DataID";')
        comments.append(f'CM_ SG_ {mid} Counter "+1 per transmission of this message, modulo 16";')
        attrs.append(f'BA_ "VFrameFormat" BO_ {mid} 14;')
        attrs.append(f'BA_ "DataID" BO_ {mid} {data_id};')
        if cycle:
            attrs.append(f'BA_ "GenMsgCycleTime" BO_ {mid} {cycle};')
        for (mname, sname), ch in CHOICES.items():
            if mname == name:
                vals.append(f"VAL_ {mid} {sname} " + " ".join(f'{i} "{c}"' for i, c in enumerate(ch)) + " ;")
    lines += txs + [""] + comments + [""]
    lines += [
        'BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","J1939PG","reserved","reserved",'
        '"reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved","StandardCAN_FD",'
        '"ExtendedCAN_FD";',
        'BA_DEF_ BO_ "GenMsgCycleTime" INT 0 65535;',
        'BA_DEF_ BO_ "DataID" INT 0 255;',
        'BA_DEF_ "BusType" STRING ;',
        'BA_DEF_DEF_ "VFrameFormat" "StandardCAN";',
        'BA_DEF_DEF_ "GenMsgCycleTime" 0;',
        'BA_DEF_DEF_ "DataID" 0;',
        'BA_DEF_DEF_ "BusType" "CAN FD";',
        'BA_ "BusType" "CAN FD";',
    ] + attrs + [""] + vals + [""]
    OUT.parent.mkdir(parents=True, exist_ok=True)
    OUT.write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

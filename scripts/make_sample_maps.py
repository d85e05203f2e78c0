"""Writes the sample maps in verifier/maps/ (run once; the JSON files are committed)."""

from __future__ import annotations

import json
import math
from pathlib import Path

OUT = Path(__file__).resolve().parents[1] / "verifier" / "maps"


def line(x0, y0, x1, y1, step=2.0):
    n = max(1, math.ceil(math.hypot(x1 - x0, y1 - y0) / step))
    return [[round(x0 + (x1 - x0) * i / n, 4), round(y0 + (y1 - y0) * i / n, 4)] for i in range(n + 1)]


def lane(id, pts, width, limit, kind="driving", left=None, right=None, successors=()):
    return {"id": id, "centerline": pts, "width": width, "speed_limit": limit, "kind": kind,
            "left": left, "right": right, "successors": list(successors)}


def write(name, description, lanes):
    doc = {"format": "fsgw-road-map", "version": 1, "name": name, "description": description, "lanes": lanes}
    (OUT / f"{name}.json").write_text(json.dumps(doc, indent=1) + "\n")


def straight():
    L, w = 400.0, 3.5
    write("straight_2lane_shoulder", "Straight road along +x: right lane (y=0), left lane (y=3.5), "
          "3.5 m shoulder on the right (y=-3.5). 16.7 m/s limit.", [
              lane("right", line(0, 0, L, 0), w, 16.7, left="left", right="shoulder"),
              lane("left", line(0, w, L, w), w, 16.7, right="right"),
              lane("shoulder", line(0, -w, L, -w), w, 16.7, kind="shoulder", left="right"),
          ])


def curved():
    w, R0 = 3.5, 150.0
    lanes = []
    names = ["lane0", "lane1", "lane2"]  # lane0 rightmost (outer? no: curve turns left, lane0 outer)
    for i, nm in enumerate(names):
        off = i * w
        pts = []
        # 60 m straight, then a left arc of radius R0 - off through 90 degrees, then 60 m straight
        pts += line(0, off, 60, off)[:-1]
        R = R0 - off
        n = 120
        for k in range(n + 1):
            th = 0.5 * math.pi * k / n
            pts.append([round(60 + R * math.sin(th), 4), round(R0 - R * math.cos(th), 4)])
        ex, ey = pts[-1]
        pts += line(ex, ey, ex, ey + 60)[1:]
        lanes.append(lane(nm, pts, w, 22.2, left=names[i + 1] if i < 2 else None,
                          right=names[i - 1] if i > 0 else None))
    write("curved_3lane", "Three lanes, 60 m straight, a 90-degree left curve (radius 150 m on the right "
          "lane), 60 m straight. 22.2 m/s limit.", lanes)


def crossing():
    w, L, X = 3.5, 200.0, 100.0
    h = w / 2
    # east-bound lane in three parts (successors), west-bound lane; a north-south road crossing at x=100
    lanes = [
        lane("east_in", line(0, -h, X - 8, -h), w, 13.9, left="west_out", successors=["east_mid"]),
        lane("east_mid", line(X - 8, -h, X + 8, -h), w, 13.9, successors=["east_out"]),
        lane("east_out", line(X + 8, -h, L, -h), w, 13.9, left="west_in"),
        lane("west_in", line(L, h, X + 8, h), w, 13.9, left="east_out", successors=["west_mid"]),
        lane("west_mid", line(X + 8, h, X - 8, h), w, 13.9, successors=["west_out"]),
        lane("west_out", line(X - 8, h, 0, h), w, 13.9, left="east_in"),
        lane("north", line(X + h, -100, X + h, 100), w, 13.9, left="south"),
        lane("south", line(X - h, 100, X - h, -100), w, 13.9, left="north"),
    ]
    write("urban_crossing", "Urban two-way road along x (east-bound y=-1.75, west-bound y=+1.75) with a "
          "two-way road crossing at x=100. 13.9 m/s limit.", lanes)


if __name__ == "__main__":
    OUT.mkdir(parents=True, exist_ok=True)
    straight()
    curved()
    crossing()

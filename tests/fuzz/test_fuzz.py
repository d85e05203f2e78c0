"""Fuzzing the untrusted inputs: the frame decoder/validator with the gateway's receive path, the config
loader and the road-map loader. Hypothesis property tests here, and a CI-sized coverage-guided atheris
run of each harness (fuzz/run.py; a longer run is documented in RELIABILITY.md)."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
from pathlib import Path

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from fuzz import targets
from gateway.config import ConfigError, parse_config
from verifier.errors import RoadMapError
from verifier.road import parse_road_map

ROOT = Path(__file__).resolve().parents[2]


@settings(max_examples=3000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.binary(min_size=0, max_size=72))
def test_random_frames_never_crash_and_accepted_frames_are_valid(data):
    targets.check_frame(data)


@settings(max_examples=1500, deadline=None)
@given(st.sampled_from(sorted(targets.codec().by_id)), st.binary(min_size=64, max_size=64), st.booleans())
def test_frames_with_a_valid_crc_are_accepted_only_within_the_dbc_ranges(fid, payload, exact):
    flags = 1 | 4 | (2 if exact else 0)
    ids = sorted(targets.codec().by_id)
    targets.check_frame(bytes([flags, ids.index(fid), 0, 0]) + payload)


json_leaf = st.none() | st.booleans() | st.integers(-2 ** 70, 2 ** 70) | st.floats() | st.text(max_size=12)
json_tree = st.recursive(json_leaf, lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=12), c,
                                                                                       max_size=5), max_leaves=25)


@settings(max_examples=1500, deadline=None)
@given(st.dictionaries(st.sampled_from(["vehicle_id", "can", "map", "cycle", "timeouts", "zenoh", "verifier",
                                        "command", "other"]), json_tree, max_size=6))
def test_config_loader_returns_a_config_or_a_config_error(doc):
    try:
        parse_config(doc)
    except ConfigError:
        pass


@settings(max_examples=1500, deadline=None)
@given(st.binary(max_size=60))
def test_mutated_example_config_is_a_config_or_a_config_error(mut):
    targets.check_config(b"\x00" + mut)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=40))
def test_mutated_sample_map_is_a_road_map_or_a_road_map_error(mut):
    targets.check_map(b"\x00" + mut)


@settings(max_examples=500, deadline=None)
@given(json_tree)
def test_any_json_is_a_road_map_or_a_road_map_error(doc):
    try:
        parse_road_map(doc, "<hypothesis>")
    except RoadMapError:
        pass


def _corpus(tmp: Path) -> Path:
    """Seed frames: one valid frame of every message of the DBC (so the fuzzer starts past the CRC)."""
    c = targets.codec()
    d = tmp / "frames"
    d.mkdir()
    ids = sorted(c.by_id)
    for i, m in enumerate(c.db.messages):
        sig = {x.name: (x.minimum if x.minimum is not None and x.minimum > 0 else 0) for x in m.signals
               if x.name not in ("CRC", "Counter")}
        msg = c.encode(m.name, sig, 0)
        (d / f"seed-{i}").write_bytes(bytes([1 | 2 | 4, ids.index(m.frame_id), 0, 0]) + bytes(msg.data))
    return d


def _atheris(target: str, runs: int, tmp: Path, *extra: str) -> dict:
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    p = subprocess.run([sys.executable, "-m", "fuzz.run", target, f"-runs={runs}", "-max_len=80",
                        f"-artifact_prefix={tmp}/", *extra], cwd=ROOT, env=env, capture_output=True, text=True,
                       timeout=900)
    out = p.stdout + p.stderr
    crashes = list(tmp.glob("crash-*"))
    assert p.returncode == 0 and not crashes, out[-4000:]
    done = re.search(r"Done (\d+) runs in (\d+) second", out)
    assert done and int(done.group(1)) == runs, out[-2000:]
    cov = re.findall(r"cov: (\d+)", out)
    return {"target": target, "runs": runs, "seconds": int(done.group(2)), "coverage": int(cov[-1]) if cov else None}


def test_atheris_ci_sized_runs(tmp_path):
    corpus = _corpus(tmp_path)
    res = [_atheris("frames", 100_000, tmp_path, str(corpus)),
           _atheris("config", 20_000, tmp_path),
           _atheris("map", 3_000, tmp_path)]
    print(json.dumps(res))
    assert res[0]["coverage"] > 100                      # the seeds took it past the CRC into validation
    out = Path(os.environ.get("FSGW_ARTIFACTS", ROOT / "artifacts"))
    out.mkdir(parents=True, exist_ok=True)
    (out / "fuzz.json").write_text(json.dumps(res))

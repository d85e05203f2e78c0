"""The gateway's table-driven E2E CRC and its encoder against cantools itself (the reference):
same CRC for any payload and DataID, same bytes as cantools' strict encode for any in-range values,
and a ValueError wherever cantools' strict encode refuses."""

import math

import cantools
import pytest
from cantools.autosar import compute_profile2_crc
from hypothesis import given, settings
from hypothesis import strategies as st

from gateway.codec import Codec
from gateway.e2e import profile2_crc

CODEC = Codec()


@settings(max_examples=2000, deadline=None)
@given(st.binary(min_size=2, max_size=64), st.integers(0, 255))
def test_crc_equals_cantools(payload, data_id):
    assert profile2_crc(payload, data_id) == compute_profile2_crc(payload, data_id)


def _values(m):
    """Any value inside each signal's DBC range (Counter and CRC are the codec's own)."""
    sig = {}
    for s in m.signals:
        if s.name in ("Counter", "CRC"):
            continue
        lo = s.minimum if s.minimum is not None else 0
        hi = s.maximum if s.maximum is not None else 0
        if s.is_float or s.scale != 1 or isinstance(lo, float):
            sig[s.name] = st.floats(lo, hi, allow_nan=False)
        else:
            sig[s.name] = st.integers(int(math.ceil(lo)), int(math.floor(hi)))
    return st.fixed_dictionaries(sig)


@pytest.mark.parametrize("name", sorted(CODEC.by_name))
@settings(max_examples=150, deadline=None)
@given(data=st.data(), counter=st.integers(0, 15))
def test_encode_equals_cantools_strict(name, data, counter):
    m = CODEC.by_name[name]
    values = data.draw(_values(m))
    msg = CODEC.encode(name, values, counter)
    ref = bytearray(m.encode({**values, "Counter": counter, "CRC": 0}, strict=True, scaling=True, padding=True))
    ref[0] = compute_profile2_crc(bytes(ref), CODEC.data_id[name])
    assert bytes(msg.data) == bytes(ref)
    assert CODEC.decode(msg, 0.0).counter == counter


@pytest.mark.parametrize("name", sorted(CODEC.by_name))
def test_out_of_range_refused_like_cantools(name):
    m = CODEC.by_name[name]
    for s in m.signals:
        if s.name in ("Counter", "CRC") or s.maximum is None:
            continue
        base = {x.name: (x.minimum if x.minimum is not None else 0) for x in m.signals
                if x.name not in ("Counter", "CRC")}
        for bad in (s.maximum + max(abs(s.scale), 1e-3), (s.minimum or 0) - max(abs(s.scale), 1e-3),
                    float("nan"), float("inf")):
            with pytest.raises(ValueError):
                CODEC.encode(name, {**base, s.name: bad}, 0)
            if math.isfinite(bad):
                with pytest.raises(cantools.database.EncodeError):
                    m.encode({**base, s.name: bad, "Counter": 0, "CRC": 0}, strict=True, scaling=True)


def test_encode_takes_numpy_numbers_and_refuses_non_numbers():
    import numpy as np

    ok = CODEC.encode("GatewayCommand", {"TimestampMs": np.int64(5), "Mode": np.int64(1), "TrajId": np.int64(2),
                                         "AccelRequest": np.float32(-1.5), "CurvatureRequest": 0.0}, 1)
    assert CODEC.decode(ok, 0.0).signals["TrajId"] == 2
    for bad in ("1", None, b"\x01"):
        with pytest.raises(ValueError):
            CODEC.encode("GatewayCommand", {"TimestampMs": 5, "Mode": bad, "TrajId": 2, "AccelRequest": 0.0,
                                            "CurvatureRequest": 0.0}, 1)

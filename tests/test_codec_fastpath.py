"""The SensorFrame / MuscleCommand fast paths of the codec equal the generic path exactly:
same bytes out, same messages in, and the same error for every bad input."""
from __future__ import annotations

import math

import numpy as np
import pytest

from musclenet.protocol import codec
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import SCHEMA_VERSION, MuscleCommand, SensorFrame, all_finite

RNG = np.random.default_rng(7)


def generic_bytes(msg) -> bytes:
    body = {"type": msg.TYPE, "v": list(SCHEMA_VERSION)}
    body.update(codec._fields_map(msg))
    return codec.pack_body(body)


def frames(n: int):
    for i in range(n):
        m, j = int(RNG.integers(0, 41)), int(RNG.integers(0, 8))
        yield SensorFrame(limb=f"limb{i % 3}", seq=int(RNG.integers(0, 1 << 40)),
                          t=float(RNG.uniform(0, 1e4)), stamp_ns=int(RNG.integers(-(1 << 62), 1 << 62)),
                          tension=RNG.normal(size=m) * 100, length=RNG.uniform(0, 1, m),
                          joint_angle=RNG.normal(size=j), ref_length=RNG.uniform(0, 1, m),
                          base_seq=int(RNG.integers(-1, 1000)))
        yield MuscleCommand(limb="left_arm", seq=int(RNG.integers(0, 1 << 40)), t=float(RNG.uniform(0, 1e4)),
                            stamp_ns=int(RNG.integers(0, 1 << 62)), ref_length=RNG.uniform(0, 1, m),
                            frame_stamp_ns=int(RNG.integers(0, 1 << 62)), base_seq=int(RNG.integers(-1, 99)),
                            n_active=int(RNG.integers(0, 5)))


def test_fast_paths_are_on() -> None:
    assert set(codec._FAST_ENCODE) == set(codec._FAST_DECODE) == {SensorFrame, MuscleCommand}


@pytest.mark.parametrize("msg", list(frames(40)), ids=lambda m: m.TYPE)
def test_same_bytes_and_same_message(msg) -> None:
    wire = codec.encode(msg)
    assert wire == generic_bytes(msg)
    fast = codec.decode(wire, type(msg))
    slow = codec._build(type(msg), codec.unpack(wire))
    assert fast == slow == msg
    names = ("tension", "length", "joint_angle", "ref_length")
    arrays = [getattr(fast, n) for n in names if hasattr(fast, n)]
    for arr in arrays:  # native, writable, and independent of the payload and of each other
        assert arr.dtype == np.float64 and arr.flags.writeable and arr.flags.c_contiguous
    for i, a in enumerate(arrays):
        for b in arrays[i + 1:]:
            assert not np.shares_memory(a, b)


def _error(fn):
    try:
        fn()
    except ProtocolError as exc:
        return type(exc), str(exc)
    return None


BAD_VALUES = [None, True, 1, -1, -2, 1 << 63, 1.5, math.nan, math.inf, "x", "Bad Name", b"", b"\0" * 7,
              np.array([math.nan]).tobytes(), np.array([1.0, math.inf]).tobytes(), np.zeros(3).tobytes(),
              [1.0], {}]


@pytest.mark.parametrize("cls", [SensorFrame, MuscleCommand])
def test_every_bad_field_gives_the_generic_error(cls) -> None:
    msg = next(m for m in frames(5) if type(m) is cls)
    body = codec.unpack(codec.encode(msg))
    for field in [k for k in body if k not in ("type", "v", "crc")]:
        for bad in BAD_VALUES + ["__missing__"]:
            b = dict(body)
            if bad == "__missing__":
                del b[field]
            else:
                b[field] = bad
            wire = codec.pack_body(dict(b))  # sealed: the error must be the field's, not the crc's
            got = _error(lambda w=wire: codec.decode(w, cls))
            want = _error(lambda b=b: codec._build(cls, b))
            assert got == want, (field, bad)


def test_encode_refuses_a_bad_name_like_the_generic_path() -> None:
    msg = next(iter(frames(1)))
    object.__setattr__(msg, "limb", "Not A Name")
    with pytest.raises(ProtocolError, match="SensorFrame.limb must be a name"):
        codec.encode(msg)


def test_all_finite_matches_numpy() -> None:
    for n in (0, 1, 10, 128, 129, 5000):
        a = RNG.normal(size=n)
        assert all_finite(a)
        if n:
            for bad in (math.nan, math.inf, -math.inf):
                b = a.copy()
                b[int(RNG.integers(0, n))] = bad
                assert not all_finite(b)

"""Property tests: decoding untrusted bytes raises only ProtocolError; valid messages round-trip."""
from __future__ import annotations

from pathlib import Path

import msgpack
import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from musclenet.protocol.codec import decode, encode
from musclenet.protocol.errors import ProtocolError
from musclenet.protocol.messages import MESSAGE_TYPES, Message, MuscleCommand, ReflexParams, SensorFrame

FIXTURES = Path(__file__).resolve().parent / "fixtures"
GOLDEN = {p.stem: p.read_bytes() for p in sorted(FIXTURES.glob("*.bin"))}
# Sized to keep the whole file well under 30 s on a loaded 2-core machine.
FUZZ = settings(max_examples=500, deadline=None, suppress_health_check=[HealthCheck.too_slow])
ROUND = settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])


def try_decode(data: bytes) -> Message | None:
    """Decode; a ProtocolError is fine, anything else propagates and fails the test."""
    try:
        msg = decode(data)
    except ProtocolError:
        return None
    assert isinstance(msg, Message)
    assert type(msg) in MESSAGE_TYPES.values()
    return msg


def test_fixtures_present() -> None:
    assert sorted(GOLDEN) == sorted(MESSAGE_TYPES)


@FUZZ
@given(st.binary(max_size=512))
def test_arbitrary_bytes(data: bytes) -> None:
    try_decode(data)


# Arbitrary msgpack documents (not just bytes): maps with our keys and odd values reach the
# schema layer rather than dying in the unpacker.
_scalars = (st.none() | st.booleans() | st.integers(min_value=-(1 << 63), max_value=(1 << 64) - 1)
            | st.floats(allow_nan=True, allow_infinity=True) | st.text(max_size=12)
            | st.binary(max_size=40))
_values = st.recursive(_scalars, lambda inner: st.lists(inner, max_size=4)
                       | st.dictionaries(st.text(max_size=8), inner, max_size=4), max_leaves=12)


@st.composite
def _envelopes(draw: st.DrawFn) -> bytes:
    type_name = draw(st.sampled_from(sorted(MESSAGE_TYPES)))
    body = {"type": type_name, "v": draw(st.sampled_from([[1, 0], [1, 3], [2, 0], [1], "1.0"]))}
    golden = msgpack.unpackb(GOLDEN[type_name], raw=False)
    for name, value in golden.items():
        if name in ("type", "v"):
            continue
        choice = draw(st.integers(0, 3))
        if choice == 0:
            body[name] = value  # keep
        elif choice == 1:
            body[name] = draw(_values)  # replace
        # 2, 3: drop (missing required fields, defaults)
    body.update(draw(st.dictionaries(st.text(max_size=6), _values, max_size=2)))
    return msgpack.packb(body, use_bin_type=True)


@FUZZ
@given(_envelopes())
def test_structured_garbage(data: bytes) -> None:
    try_decode(data)


_fixture_names = st.sampled_from(sorted(GOLDEN))


@FUZZ
@given(_fixture_names, st.data())
def test_byte_flips(type_name: str, data: st.DataObject) -> None:
    buf = bytearray(GOLDEN[type_name])
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(buf) - 1))
        buf[i] = data.draw(st.integers(0, 255))
    try_decode(bytes(buf))


@FUZZ
@given(_fixture_names, st.data())
def test_insertions_and_deletions(type_name: str, data: st.DataObject) -> None:
    buf = bytearray(GOLDEN[type_name])
    for _ in range(data.draw(st.integers(1, 3))):
        i = data.draw(st.integers(0, len(buf)))
        if data.draw(st.booleans()) and i < len(buf):
            del buf[i:i + data.draw(st.integers(1, 9))]
        else:
            buf[i:i] = data.draw(st.binary(min_size=1, max_size=9))
    try_decode(bytes(buf))


@FUZZ
@given(_fixture_names, st.data())
def test_truncation_then_flip(type_name: str, data: st.DataObject) -> None:
    golden = GOLDEN[type_name]
    n = data.draw(st.integers(0, len(golden) - 1))
    buf = bytearray(golden[:n])
    if buf and data.draw(st.booleans()):
        # a flip may turn a prefix into a valid, shorter message (e.g. a map header announcing
        # fewer entries): only "ProtocolError or a valid message" is required then
        buf[data.draw(st.integers(0, len(buf) - 1))] ^= 1 << data.draw(st.integers(0, 7))
        try_decode(bytes(buf))
        return
    try:
        decode(bytes(buf))
    except ProtocolError:
        return
    raise AssertionError(f"a {n}-byte prefix of {type_name} decoded")


def test_every_truncation_of_every_fixture() -> None:
    """Exhaustive, not sampled: every strict prefix of every fixture is refused."""
    for type_name, golden in GOLDEN.items():
        for n in range(len(golden)):
            try:
                decode(golden[:n])
            except ProtocolError:
                continue
            raise AssertionError(f"{n}-byte prefix of {type_name} decoded")


def test_every_single_byte_flip_of_sensor_frame() -> None:
    """Exhaustive XOR of each byte with a few masks: only ProtocolError, never a crash."""
    golden = GOLDEN["SensorFrame"]
    for i in range(len(golden)):
        for mask in (0x01, 0x80, 0xFF):
            buf = bytearray(golden)
            buf[i] ^= mask
            try_decode(bytes(buf))


# -- round trips of random valid messages --------------------------------------------------------

_finite = st.floats(allow_nan=False, allow_infinity=False, width=64)
_names = st.from_regex(r"[a-z0-9][a-z0-9_\-]{0,20}", fullmatch=True)
_int64 = st.integers(min_value=-(1 << 63), max_value=(1 << 63) - 1)
_seq = st.integers(min_value=0, max_value=(1 << 63) - 1)
_seq_or_none = st.integers(min_value=-1, max_value=(1 << 63) - 1)


def _arrays(n: int) -> st.SearchStrategy[np.ndarray]:
    return st.lists(_finite, min_size=n, max_size=n).map(lambda xs: np.array(xs, dtype=np.float64))


@st.composite
def sensor_frames(draw: st.DrawFn) -> SensorFrame:
    n, m = draw(st.integers(0, 16)), draw(st.integers(0, 8))
    return SensorFrame(limb=draw(_names), seq=draw(_seq), t=draw(_finite), stamp_ns=draw(_int64),
                       tension=draw(_arrays(n)), length=draw(_arrays(n)), joint_angle=draw(_arrays(m)),
                       ref_length=draw(_arrays(n)), base_seq=draw(_seq_or_none))


@st.composite
def muscle_commands(draw: st.DrawFn) -> MuscleCommand:
    n = draw(st.integers(0, 16))
    return MuscleCommand(limb=draw(_names), seq=draw(_seq), t=draw(_finite), stamp_ns=draw(_int64),
                         ref_length=draw(_arrays(n)), frame_stamp_ns=draw(_int64),
                         base_seq=draw(_seq_or_none), n_active=draw(st.integers(0, 16)))


@st.composite
def reflex_params(draw: st.DrawFn) -> ReflexParams:
    n = draw(st.integers(0, 12))
    rows = tuple(tuple(draw(st.lists(st.integers(0, n - 1), max_size=n))) for _ in range(n))
    positive = st.floats(min_value=1e-12, max_value=1e6, allow_nan=False)
    return ReflexParams(
        limb=draw(_names), c_prime=draw(positive), dl_stretch=draw(st.floats(0.0, 0.1)),
        dt_loose=draw(positive), enabled=draw(st.booleans()), retrigger=draw(st.booleans()),
        trigger=draw(st.sampled_from(["tension", "velocity"])), c_velocity=draw(positive),
        inhibition=rows, apply_seq=draw(_seq_or_none))


def _round_trip(msg: Message) -> None:
    data = encode(msg)
    back = decode(data)
    assert type(back) is type(msg)
    assert back == msg
    assert encode(back) == data


@ROUND
@given(sensor_frames())
def test_sensor_frame_round_trip(msg: SensorFrame) -> None:
    _round_trip(msg)
    # float64 bit patterns survive exactly (including -0.0 and subnormals)
    back = decode(encode(msg))
    assert back.tension.tobytes() == msg.tension.tobytes()  # type: ignore[attr-defined]


@ROUND
@given(muscle_commands())
def test_muscle_command_round_trip(msg: MuscleCommand) -> None:
    _round_trip(msg)


@ROUND
@given(reflex_params())
def test_reflex_params_round_trip(msg: ReflexParams) -> None:
    _round_trip(msg)

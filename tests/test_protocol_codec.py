"""The msgpack codec: round trips, golden byte fixtures, and every error class."""
from __future__ import annotations

import importlib.util
import math
import struct
import sys
from dataclasses import MISSING, fields
from pathlib import Path
from typing import Any

import msgpack
import numpy as np
import pytest

from musclenet.protocol import codec
from musclenet.protocol.codec import MAX_MESSAGE_BYTES, decode, decode_as, encode, unpack
from musclenet.protocol.errors import (
    ArrayLengthError,
    NonFiniteError,
    ProtocolError,
    SchemaError,
    TruncatedError,
    UnknownTypeError,
    VersionError,
)
from musclenet.protocol.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    LimbInfo,
    Message,
    MuscleCommand,
    NodeEvent,
    NodeInfo,
    PlantInfo,
    ReflexParams,
    SensorFrame,
)

FIXTURES = Path(__file__).resolve().parent / "fixtures"


def _load_generator() -> Any:
    spec = importlib.util.spec_from_file_location("musclenet_test_make_fixtures",
                                                  FIXTURES / "make_fixtures.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[spec.name] = module
    spec.loader.exec_module(module)
    return module


GEN = _load_generator()
REFERENCE: dict[str, Message] = GEN.reference_messages()
TYPE_NAMES = sorted(MESSAGE_TYPES)


def raw(data: bytes) -> dict[str, Any]:
    return msgpack.unpackb(data, raw=False)


def pack(body: Any) -> bytes:
    return msgpack.packb(body, use_bin_type=True)


def ref_body(type_name: str) -> dict[str, Any]:
    return raw(encode(REFERENCE[type_name]))


def f8(*values: float) -> bytes:
    return struct.pack(f"<{len(values)}d", *values)


# -- round trips and golden fixtures -------------------------------------------------------------

@pytest.mark.parametrize("type_name", TYPE_NAMES)
def test_reference_messages_use_no_defaults(type_name: str) -> None:
    """The reference content exercises every field: nothing sits at its default value."""
    msg = REFERENCE[type_name]
    cls = type(msg)
    required = {f.name: getattr(msg, f.name) for f in fields(cls)
                if f.default is MISSING and f.default_factory is MISSING}
    defaults = cls(**required)
    for f in fields(cls):
        if f.name not in required:
            assert getattr(msg, f.name) != getattr(defaults, f.name), f"{f.name} is at its default"


@pytest.mark.parametrize("type_name", TYPE_NAMES)
def test_round_trip(type_name: str) -> None:
    msg = REFERENCE[type_name]
    back = decode(encode(msg))
    assert type(back) is type(msg)
    assert back == msg
    assert decode_as(encode(msg), type(msg)) == msg
    assert encode(back) == encode(msg)


@pytest.mark.parametrize("type_name", TYPE_NAMES)
def test_golden_fixture(type_name: str) -> None:
    golden = GEN.fixture_path(type_name).read_bytes()
    msg = REFERENCE[type_name]
    assert encode(msg) == golden, f"wire format of {type_name} changed; see tests/fixtures/make_fixtures.py"
    back = decode(golden)
    assert type(back) is type(msg)
    assert back == msg


def test_fixture_set_matches_message_types() -> None:
    assert sorted(p.stem for p in FIXTURES.glob("*.bin")) == TYPE_NAMES


@pytest.mark.parametrize("buffer", [bytes, bytearray, memoryview])
def test_decode_accepts_any_buffer(buffer: Any) -> None:
    golden = GEN.fixture_path("SensorFrame").read_bytes()
    assert decode(buffer(golden)) == REFERENCE["SensorFrame"]


def test_sensor_frame_layout_is_as_documented() -> None:
    """Independent of the codec: the envelope, key order and float64 bin encoding."""
    golden = GEN.fixture_path("SensorFrame").read_bytes()
    assert golden[0] == 0x8B  # fixmap of 11 entries: type, v + 9 fields
    body = msgpack.unpackb(golden, raw=False)
    assert list(body) == ["type", "v", "limb", "seq", "t", "stamp_ns", "tension", "length",
                          "joint_angle", "ref_length", "base_seq"]
    assert body["type"] == "SensorFrame"
    assert body["v"] == [1, 2] == list(SCHEMA_VERSION)
    assert body["tension"] == f8(20.0, 35.5, -1.25)
    assert body["length"] == f8(0.25, 0.3125, 0.2)
    assert body["joint_angle"] == f8(0.5, -0.125)
    assert body["ref_length"] == f8(0.24, 0.3025, 0.2)
    # t is a msgpack float64 (0xcb), never float32.
    assert b"\xa1t\xcb" + struct.pack(">d", 2.468) in golden
    # bin 8 header, then 24 bytes of little-endian doubles.
    assert b"\xa7tension\xc4\x18" + f8(20.0, 35.5, -1.25) in golden


def test_empty_arrays_round_trip() -> None:
    msg = SensorFrame(limb="x", seq=0, t=0.0, stamp_ns=0, tension=[], length=[], joint_angle=[],
                      ref_length=[])
    assert decode(encode(msg)) == msg
    assert raw(encode(msg))["tension"] == b""


def test_decoded_arrays_are_native_float64_and_writable_copies() -> None:
    payload = GEN.fixture_path("SensorFrame").read_bytes()
    msg = decode_as(payload, SensorFrame)
    assert msg.tension.dtype == np.float64 and msg.tension.flags.writeable
    length = msg.length.copy()
    msg.tension[:] = 1.0  # must not raise (not a read-only view of the payload) ...
    np.testing.assert_array_equal(msg.length, length)  # ... and writes no other field
    assert decode_as(payload, SensorFrame) == GEN.reference_messages()["SensorFrame"]


# -- envelope: type and version ------------------------------------------------------------------

def test_unknown_type() -> None:
    body = ref_body("SensorFrame")
    body["type"] = "SensorFrame2"
    with pytest.raises(UnknownTypeError, match="SensorFrame2"):
        decode(pack(body))


@pytest.mark.parametrize("type_value", [None, 3, b"SensorFrame", ["SensorFrame"]])
def test_missing_or_non_string_type(type_value: Any) -> None:
    body = ref_body("SensorFrame")
    if type_value is None:
        del body["type"]
    else:
        body["type"] = type_value
    with pytest.raises(SchemaError, match="type"):
        decode(pack(body))


def test_expect_mismatch_is_unknown_type() -> None:
    with pytest.raises(UnknownTypeError, match="expected MuscleCommand, got SensorFrame"):
        decode(encode(REFERENCE["SensorFrame"]), MuscleCommand)


@pytest.mark.parametrize("version", [[2, 0], [0, 0], [0, 9], [-1, 0],
                                     [SCHEMA_VERSION[0] + 1, SCHEMA_VERSION[1]]])
def test_other_major_is_refused(version: list[int]) -> None:
    body = ref_body("SensorFrame")
    body["v"] = version
    with pytest.raises(VersionError, match="major"):
        decode(pack(body))


@pytest.mark.parametrize("version", [None, [1], [1, 0, 0], "1.0", [1.0, 0], [True, 0], [1, False],
                                     {"major": 1}])
def test_malformed_version(version: Any) -> None:
    body = ref_body("SensorFrame")
    if version is None:
        del body["v"]
    else:
        body["v"] = version
    with pytest.raises(VersionError):
        decode(pack(body))


@pytest.mark.parametrize("type_name", TYPE_NAMES)
def test_newer_minor_accepted_and_unknown_fields_ignored(type_name: str) -> None:
    body = ref_body(type_name)
    body["v"] = [SCHEMA_VERSION[0], SCHEMA_VERSION[1] + 7]
    body["a_field_from_the_future"] = {"nested": [1, 2.5, "x", b"\x00"]}
    body["zz"] = None
    assert decode(pack(body)) == REFERENCE[type_name]


def test_newer_minor_with_field_order_shuffled() -> None:
    body = ref_body("MuscleCommand")
    shuffled = dict(reversed(list(body.items())))
    assert decode(pack(shuffled)) == REFERENCE["MuscleCommand"]


def test_older_minor_missing_defaulted_fields_gets_defaults() -> None:
    body = ref_body("SensorFrame")
    del body["base_seq"]
    msg = decode_as(pack(body), SensorFrame)
    assert msg.base_seq == -1


# -- arrays ---------------------------------------------------------------------------------------

@pytest.mark.parametrize("nbytes", [1, 7, 9, 23, 25])
def test_array_bytes_not_multiple_of_8(nbytes: int) -> None:
    body = ref_body("SensorFrame")
    body["tension"] = bytes(nbytes)
    with pytest.raises(ArrayLengthError, match="tension"):
        decode(pack(body))


def test_tension_length_mismatch() -> None:
    body = ref_body("SensorFrame")
    body["length"] = f8(0.1, 0.2)
    with pytest.raises(ArrayLengthError, match="differ in length"):
        decode(pack(body))
    with pytest.raises(ArrayLengthError):
        SensorFrame(limb="x", seq=0, t=0.0, stamp_ns=0, tension=[1.0, 2.0], length=[1.0], joint_angle=[],
                    ref_length=[1.0, 2.0])


def test_expect_shape() -> None:
    frame = REFERENCE["SensorFrame"]  # 3 muscles, 2 joints
    frame.expect_shape(3, 2)
    frame.expect_shape(3)
    with pytest.raises(ArrayLengthError, match=r"SensorFrame.tension has 3 elements, expected 4"):
        frame.expect_shape(4, 2)
    with pytest.raises(ArrayLengthError, match=r"joint_angle has 2 elements, expected 3"):
        frame.expect_shape(3, 3)
    cmd = REFERENCE["MuscleCommand"]
    cmd.expect_shape(3)
    with pytest.raises(ArrayLengthError, match="ref_length"):
        cmd.expect_shape(2)


def test_array_over_element_limit() -> None:
    body = ref_body("MuscleCommand")
    body["ref_length"] = bytes(8 * 4097)
    with pytest.raises(ArrayLengthError, match="4097"):
        decode(pack(body))
    body["ref_length"] = bytes(8 * 4096)
    assert len(decode_as(pack(body), MuscleCommand).ref_length) == 4096


@pytest.mark.parametrize("value", [[0.1, 0.2, 0.3], "abc", 1.0, None])
def test_float_array_must_be_bin(value: Any) -> None:
    body = ref_body("MuscleCommand")
    body["ref_length"] = value
    with pytest.raises(SchemaError, match="ref_length"):
        decode(pack(body))


def test_array_must_be_one_dimensional() -> None:
    with pytest.raises(ArrayLengthError, match="1-D"):
        MuscleCommand(limb="x", seq=0, t=0.0, stamp_ns=0, ref_length=np.zeros((2, 2)))


# -- non-finite -----------------------------------------------------------------------------------

@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("field_name", ["tension", "length", "joint_angle", "ref_length"])
def test_non_finite_array_element(field_name: str, bad: float) -> None:
    body = ref_body("SensorFrame")
    body[field_name] = f8(1.0, bad, 2.0) if field_name != "joint_angle" else f8(bad, 0.0)
    with pytest.raises(NonFiniteError, match=field_name):
        decode(pack(body))


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize("type_name,field_name", [("SensorFrame", "t"), ("ReflexParams", "c_prime"),
                                                  ("ReflexEvent", "delta_f"), ("PostureTarget", "duration"),
                                                  ("LimbInfo", "max_tension")])
def test_non_finite_scalar(type_name: str, field_name: str, bad: float) -> None:
    body = ref_body(type_name)
    body[field_name] = bad
    with pytest.raises(NonFiniteError, match=field_name):
        decode(pack(body))


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_non_finite_in_float_list_and_map(bad: float) -> None:
    body = ref_body("LimbInfo")
    body["joint_lower"] = [-1.0, bad]
    with pytest.raises(NonFiniteError, match="joint_lower"):
        decode(pack(body))
    body = ref_body("DisturbanceRequest")
    body["params"] = {"force": bad}
    with pytest.raises(NonFiniteError, match="force"):
        decode(pack(body))
    body = ref_body("NodeStatus")
    body["counters"] = {"x": bad}
    with pytest.raises(NonFiniteError):
        decode(pack(body))


def test_non_finite_refused_at_construction() -> None:
    with pytest.raises(NonFiniteError, match=r"tension has non-finite values at \[1\]"):
        SensorFrame(limb="x", seq=0, t=0.0, stamp_ns=0, tension=[1.0, math.nan], length=[1.0, 1.0],
                    joint_angle=[], ref_length=[1.0, 1.0])
    with pytest.raises(NonFiniteError, match="t is not finite"):
        MuscleCommand(limb="x", seq=0, t=math.inf, stamp_ns=0, ref_length=[])


# -- truncation, garbage, size --------------------------------------------------------------------

@pytest.mark.parametrize("type_name", TYPE_NAMES)
def test_every_prefix_is_refused(type_name: str) -> None:
    golden = GEN.fixture_path(type_name).read_bytes()
    for n in range(len(golden)):
        with pytest.raises(TruncatedError):
            decode(golden[:n])


def test_trailing_bytes_are_refused() -> None:
    golden = GEN.fixture_path("SensorFrame").read_bytes()
    with pytest.raises(TruncatedError, match="trailing"):
        decode(golden + b"\x00")
    with pytest.raises(TruncatedError):
        decode(golden + golden)


@pytest.mark.parametrize("data", [b"\xc1", b"\xff" * 3, b"\x92\x01\x02", b"\x01", b"\xa3abc", b"\xc0"])
def test_not_a_message(data: bytes) -> None:
    with pytest.raises(ProtocolError):
        decode(data)


@pytest.mark.parametrize("value", [[1, 2], "SensorFrame", 7, None, b"\x00"])
def test_top_level_must_be_a_map(value: Any) -> None:
    with pytest.raises(SchemaError, match="map"):
        decode(pack(value))


def test_oversized_payload_refused_before_unpacking() -> None:
    with pytest.raises(SchemaError, match="exceeds"):
        decode(b"\x00" * (MAX_MESSAGE_BYTES + 1))
    big = NodeEvent(node="n", kind="k", text="x" * MAX_MESSAGE_BYTES)
    data = encode(big)
    assert len(data) > MAX_MESSAGE_BYTES
    with pytest.raises(SchemaError, match="exceeds"):
        decode(data)
    fits = NodeEvent(node="n", kind="k", text="x" * (MAX_MESSAGE_BYTES - 200))
    assert len(encode(fits)) <= MAX_MESSAGE_BYTES
    assert decode(encode(fits)) == fits


def test_deep_nesting_is_a_protocol_error() -> None:
    data = b"\x81\xa4type" + b"\x91" * 100_000 + b"\xc0"
    with pytest.raises(ProtocolError):
        decode(data)


# -- field types and required fields --------------------------------------------------------------

WRONG_TYPES = [
    ("SensorFrame", "seq", True, "integer"),
    ("SensorFrame", "seq", 1.0, "integer"),
    ("SensorFrame", "seq", "12", "integer"),
    ("SensorFrame", "stamp_ns", 1 << 63, "64-bit"),
    ("SensorFrame", "stamp_ns", (1 << 64) - 1, "64-bit"),
    ("SensorFrame", "t", True, "number"),
    ("SensorFrame", "t", "0.5", "number"),
    ("SensorFrame", "t", None, "number"),
    ("SensorFrame", "limb", 3, "string"),
    ("SensorFrame", "limb", b"left_arm", "string"),
    ("SensorFrame", "limb", "Left Arm", "name"),
    ("SensorFrame", "limb", "", "name"),
    ("ReflexParams", "enabled", 1, "boolean"),
    ("ReflexParams", "retrigger", "true", "boolean"),
    ("ReflexParams", "inhibition", [[1], "x", [1]], "array of int"),
    ("ReflexParams", "inhibition", {"0": [1]}, "array"),
    ("ReflexParams", "inhibition", [[True], [0], [1]], "integer"),
    ("ReflexEvent", "inhibited", [8, 9.0], "integer"),
    ("ReflexEvent", "inhibited", 8, "array"),
    ("LimbInfo", "muscle_names", ["a", 1, "c"], "string"),
    ("LimbInfo", "joint_lower", [0.0, True], "number"),
    ("PlantInfo", "limbs", [{"name": "x"}], "required field"),
    ("PlantInfo", "limbs", ["x"], "map"),
    ("PlantInfo", "limbs", {}, "LimbInfo"),
    ("PlantInfo", "units", {"tension": 1.0}, "string"),
    ("PlantInfo", "units", ["tension"], "map"),
    ("DisturbanceRequest", "params", {"force": "big"}, "number"),
    ("NodeEvent", "data", {b"k": 1.0}, "string"),
    ("NodeEvent", "text", None, "string"),
]


@pytest.mark.parametrize("type_name,field_name,value,hint", WRONG_TYPES)
def test_wrong_field_type(type_name: str, field_name: str, value: Any, hint: str) -> None:
    body = ref_body(type_name)
    body[field_name] = value
    with pytest.raises(SchemaError, match=hint):
        decode(pack(body))


@pytest.mark.parametrize("type_name,field_name,value", [
    ("SensorFrame", "seq", -1), ("SensorFrame", "base_seq", -2), ("MuscleCommand", "n_active", -1),
    ("BaseReference", "seq", -1), ("BaseReference", "next_seq", -3), ("ReflexParams", "apply_seq", -2),
    ("ReflexParams", "trigger", "position"), ("ReflexParams", "c_prime", 0.0),
    ("ReflexParams", "dl_stretch", -0.001), ("ReflexParams", "dt_loose", 0.0),
    ("ReflexParams", "inhibition", [[3], [0], [1]]), ("ReflexEvent", "kind", "tendon"),
    ("PostureTarget", "feedback", 2), ("PostureTarget", "duration", -1.0),
    ("PlantInfo", "control_hz", 0.0), ("PlantInfo", "clock", "fast"),
    ("NodeInfo", "answers", ["command"]), ("NodeInfo", "answers", ["command:Left"]),
    ("NodeInfo", "period_ticks", -1), ("NodeEvent", "level", "fatal"), ("NodeEvent", "seq", -2),
    ("LimbInfo", "muscle_numbers", [8, 9]), ("LimbInfo", "inhibition", [[5], [0], [1]]),
    ("LimbInfo", "max_length_rate", 0.0), ("LimbInfo", "max_tension", -1.0), ("LimbInfo", "spring_k", -1.0),
    ("LimbInfo", "length_max", [0.4, 0.41, 0.0]), ("LimbInfo", "joint_upper", [-2.0, 2.25]),
])
def test_out_of_range_value(type_name: str, field_name: str, value: Any) -> None:
    body = ref_body(type_name)
    body[field_name] = value
    with pytest.raises(SchemaError):
        decode(pack(body))


def _required(type_name: str) -> list[str]:
    return [f.name for f in fields(MESSAGE_TYPES[type_name]) if f.default is MISSING]


@pytest.mark.parametrize("type_name,field_name",
                         [(t, f) for t in TYPE_NAMES for f in _required(t)])
def test_missing_required_field(type_name: str, field_name: str) -> None:
    body = ref_body(type_name)
    del body[field_name]
    with pytest.raises(SchemaError, match=rf"required field '{field_name}' is missing"):
        decode(pack(body))


def test_missing_field_inside_nested_limb_info() -> None:
    body = ref_body("PlantInfo")
    del body["limbs"][1]["max_tension"]
    with pytest.raises(SchemaError, match="LimbInfo: required field 'max_tension'"):
        decode(pack(body))


def test_required_fields_are_the_documented_ones() -> None:
    """A change here is a major version bump (see docs/protocol.md)."""
    assert _required("SensorFrame") == ["limb", "seq", "t", "stamp_ns", "tension", "length", "joint_angle",
                                        "ref_length"]
    assert _required("MuscleCommand") == ["limb", "seq", "t", "stamp_ns", "ref_length"]
    assert _required("BaseReference") == ["limb", "seq", "t", "stamp_ns", "ref_length"]
    assert _required("ReflexParams") == ["limb"]
    assert _required("NodeInfo") == ["kind", "name"]


# -- encoder side ---------------------------------------------------------------------------------

def test_encode_refuses_invalid_name() -> None:
    with pytest.raises(SchemaError, match=r"NodeEvent.kind must be a name"):
        encode(NodeEvent(node="plant/plant", kind="Watchdog Hold", text=""))
    with pytest.raises(SchemaError, match=r"LimbInfo.name"):
        limb = REFERENCE["LimbInfo"]
        encode(PlantInfo(robot="musashi", limbs=(LimbInfo(**{**limb.__dict__, "name": "L"}),),
                         control_hz=500.0, physics_hz=500.0))


def test_encode_writes_float_fields_as_float64_even_for_ints() -> None:
    msg = ReflexParams(limb="x", c_prime=15, dl_stretch=0, dt_loose=1)  # type: ignore[arg-type]
    body = raw(encode(msg))
    assert isinstance(body["c_prime"], float) and isinstance(body["dl_stretch"], float)
    assert b"\xa7c_prime\xcb" in encode(msg)


def test_integer_valued_float_on_the_wire_is_accepted() -> None:
    body = ref_body("SensorFrame")
    body["t"] = 3
    assert decode_as(pack(body), SensorFrame).t == 3.0


def test_float32_on_the_wire_is_accepted() -> None:
    body = ref_body("SensorFrame")
    body["t"] = 0.5
    data = msgpack.packb(body, use_bin_type=True, use_single_float=True)
    assert decode_as(data, SensorFrame).t == 0.5


def test_node_info_answers_format() -> None:
    assert NodeInfo(kind="limb", name="l", answers=("command:left_arm", "base:right_arm")).answers == (
        "command:left_arm", "base:right_arm")
    for bad in ("command", "command:", ":left_arm", "command:left_arm:x", "Command:left_arm"):
        with pytest.raises(SchemaError, match="stream:limb"):
            NodeInfo(kind="limb", name="l", answers=(bad,))


def test_unpack_returns_the_raw_map() -> None:
    body = unpack(GEN.fixture_path("NodeInfo").read_bytes())
    assert body["type"] == "NodeInfo" and body["answers"] == ["command:left_arm"]


def test_max_message_bytes_is_one_mebibyte() -> None:
    assert codec.MAX_MESSAGE_BYTES == 1 << 20


def test_protocol_doc_hex_dump_matches_the_fixture() -> None:
    """docs/protocol.md §12 shows the SensorFrame fixture; keep the two in step."""
    doc = (Path(__file__).resolve().parent.parent / "docs" / "protocol.md").read_text(encoding="utf-8")
    section = doc.split("## 12.", 1)[1].split("## 13.", 1)[0]
    dumped = bytearray()
    for line in section.splitlines():
        line = line.strip()
        if len(line) > 10 and line[8] == ":" and all(c in "0123456789abcdef" for c in line[:8]):
            assert int(line[:8], 16) == len(dumped)
            dumped += bytes.fromhex(line[10:10 + 3 * 16].strip())
    assert bytes(dumped) == GEN.fixture_path("SensorFrame").read_bytes()
    assert f"({len(dumped)} bytes)" in section

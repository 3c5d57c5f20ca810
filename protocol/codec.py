"""msgpack encoding of musclenet messages.

A message is a msgpack map with string keys: ``"type"`` (the class's TYPE), ``"v"`` (the
schema version ``[major, minor]``) and one entry per field. Float arrays (``f8[]``) are
msgpack ``bin`` holding little-endian IEEE-754 float64 values back to back (8 bytes per
element, no header), so 10 tensions cost 82 bytes. Everything else is plain msgpack.

Since schema 1.2 every message ends with the map entry ``"crc"``: a uint32 (always written as
msgpack ``uint32``, ``0xce`` + 4 bytes big-endian) holding the CRC-32 (zlib's, the IEEE
polynomial) of every byte of the message before that entry. A 1.2+ message without it, or
with one that does not match, is refused (``IntegrityError``): a flipped bit anywhere in a
copy of a real message is caught, so a corrupted copy can never pass for the original. It is
no defence against a deliberate forger, who recomputes it (authentication is: see
docs/reliability.md). Messages of schema 1.0/1.1 carry none and are accepted as before.

``decode`` accepts any bytes: whatever is wrong, it raises a ``ProtocolError`` subclass that
says what, and nothing else.
"""
from __future__ import annotations

import math
import zlib
from dataclasses import MISSING, fields
from typing import Any, TypeVar

import msgpack
import numpy as np

from musclenet.protocol.errors import (
    ArrayLengthError,
    IntegrityError,
    NonFiniteError,
    ProtocolError,
    SchemaError,
    TruncatedError,
    UnknownTypeError,
    VersionError,
)
from musclenet.protocol.keys import is_name
from musclenet.protocol.messages import (
    MESSAGE_TYPES,
    SCHEMA_VERSION,
    LimbInfo,
    Message,
    MuscleCommand,
    SensorFrame,
    all_finite,
)

M = TypeVar("M", bound=Message)

#: Largest payload any node accepts; bigger ones are refused before unpacking.
MAX_MESSAGE_BYTES = 1 << 20
_F8 = np.dtype("<f8")
_unpackb = msgpack.unpackb
_MAX_ARRAY = 4096
_INT64_MIN, _INT64_MAX = -(1 << 63), (1 << 63) - 1
#: the trailer: fixstr "crc", the uint32 marker, then 4 bytes of CRC-32
_CRC_ENTRY = b"\xa3crc\xce"
_CRC_TAIL = len(_CRC_ENTRY) + 4
#: the first schema minor whose messages must carry the crc
CRC_SINCE = (1, 2)
_packb = msgpack.packb


def pack_body(body: dict[str, Any]) -> bytes:
    """The wire bytes of a message map (``type``, ``v``, fields), sealed with its ``crc``."""
    body.pop("crc", None)
    body["crc"] = 0xFFFFFFFF  # a placeholder that msgpack writes as uint32, like every crc
    raw = _packb(body, use_bin_type=True)
    del body["crc"]
    return raw[:-4] + (zlib.crc32(raw[:-_CRC_TAIL]) & 0xFFFFFFFF).to_bytes(4, "big")


def _check_crc(data: bytes, body: dict[str, Any], version: list[int]) -> None:
    crc = body.get("crc")
    if crc is None and (version[0], version[1]) < CRC_SINCE:
        return
    if type(crc) is not int or data[-_CRC_TAIL:-4] != _CRC_ENTRY:
        raise IntegrityError(f"{body['type']}: a schema {version[0]}.{version[1]} message must end "
                             "with its uint32 'crc' entry")
    if zlib.crc32(data[:-_CRC_TAIL]) != crc:
        raise IntegrityError(f"{body['type']}: crc does not match the message's bytes (corrupted)")


def _encode_value(kind: str, value: Any) -> Any:
    if kind == "f8[]":
        return np.ascontiguousarray(value, dtype=_F8).tobytes()
    if kind == "LimbInfo[]":
        return [_fields_map(limb) for limb in value]
    if kind in ("int[]", "str[]", "float[]"):
        return list(value)
    if kind == "int[][]":
        return [list(row) for row in value]
    if kind == "float":
        return float(value)
    if kind == "int":
        return int(value)
    if kind == "bool":
        return bool(value)
    return value


def _fields_map(msg: Message) -> dict[str, Any]:
    out = {}
    for f in fields(msg):  # type: ignore[arg-type]
        value = getattr(msg, f.name)
        if f.metadata["wire"] == "name" and not is_name(value):
            raise SchemaError(f"{msg.TYPE}.{f.name} must be a name (1-63 of a-z 0-9 _ -), got {value!r}")
        out[f.name] = _encode_value(f.metadata["wire"], value)
    return out


def encode(msg: Message) -> bytes:
    """The wire bytes of ``msg``."""
    fast = _FAST_ENCODE.get(type(msg))
    if fast is not None:
        return fast(msg)
    body = {"type": msg.TYPE, "v": list(SCHEMA_VERSION)}
    body.update(_fields_map(msg))
    return pack_body(body)


def _bad(name: str, kind: str, value: Any) -> SchemaError:
    return SchemaError(f"field {name!r} must be {kind}, got {type(value).__name__}")


def _decode_value(name: str, kind: str, value: Any) -> Any:  # noqa: C901 - one branch per kind
    if kind == "f8[]":
        if not isinstance(value, bytes):
            raise _bad(name, "bin (little-endian float64 array)", value)
        if len(value) % 8:
            raise ArrayLengthError(f"field {name!r}: {len(value)} bytes is not a whole number of float64")
        arr = np.frombuffer(value, dtype=_F8)
        if len(arr) > _MAX_ARRAY:
            raise ArrayLengthError(f"field {name!r}: {len(arr)} elements, more than {_MAX_ARRAY}")
        if not all_finite(arr):
            raise NonFiniteError(f"field {name!r} has non-finite values")
        return arr.astype(np.float64)  # native byte order, owned copy
    if kind == "float":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise _bad(name, "a number", value)
        if not math.isfinite(value):
            raise NonFiniteError(f"field {name!r} is not finite: {value!r}")
        return float(value)
    if kind == "int":
        if isinstance(value, bool) or not isinstance(value, int):
            raise _bad(name, "an integer", value)
        if not _INT64_MIN <= value <= _INT64_MAX:
            raise SchemaError(f"field {name!r}: {value} does not fit in a signed 64-bit integer")
        return value
    if kind == "bool":
        if not isinstance(value, bool):
            raise _bad(name, "a boolean", value)
        return value
    if kind in ("str", "name"):
        if not isinstance(value, str):
            raise _bad(name, "a string", value)
        if kind == "name" and not is_name(value):
            raise SchemaError(f"field {name!r} must be a name (1-63 of a-z 0-9 _ -, not starting "
                              f"with _ or -), got {value!r}")
        return value
    if kind in ("int[]", "str[]", "float[]"):
        item = {"int[]": "int", "str[]": "str", "float[]": "float"}[kind]
        if not isinstance(value, list) or len(value) > _MAX_ARRAY:
            raise _bad(name, f"an array of {item}", value)
        return tuple(_decode_value(f"{name}[]", item, v) for v in value)
    if kind == "int[][]":
        if not isinstance(value, list) or len(value) > _MAX_ARRAY:
            raise _bad(name, "an array of integer arrays", value)
        return tuple(_decode_value(f"{name}[]", "int[]", row) for row in value)
    if kind in ("dict[str,float]", "dict[str,str]"):
        item = "float" if kind.endswith("float]") else "str"
        if not isinstance(value, dict):
            raise _bad(name, "a map", value)
        return {_decode_value(f"{name} key", "str", k): _decode_value(f"{name}[{k!r}]", item, v)
                for k, v in value.items()}
    if kind == "LimbInfo[]":
        if not isinstance(value, list) or len(value) > 64:
            raise _bad(name, "an array of LimbInfo maps", value)
        return tuple(_build(LimbInfo, v) for v in value)
    raise SchemaError(f"field {name!r} has unknown wire kind {kind!r}")  # pragma: no cover


def _build(cls: type[M], body: Any) -> M:
    if not isinstance(body, dict):
        raise SchemaError(f"{cls.TYPE} must be a map, got {type(body).__name__}")
    kwargs: dict[str, Any] = {}
    for f in fields(cls):  # type: ignore[arg-type]
        if f.name in body:
            kwargs[f.name] = _decode_value(f.name, f.metadata["wire"], body[f.name])
        elif f.default is MISSING:
            raise SchemaError(f"{cls.TYPE}: required field {f.name!r} is missing")
    try:
        return cls(**kwargs)
    except ProtocolError:
        raise
    except (TypeError, ValueError, KeyError, OverflowError) as exc:  # constructor's own checks
        raise SchemaError(f"{cls.TYPE}: {exc}") from None


def unpack(data: bytes | bytearray | memoryview) -> dict[str, Any]:
    """Unpack the envelope and check type and version; return the raw map."""
    if len(data) > MAX_MESSAGE_BYTES:
        raise SchemaError(f"message of {len(data)} bytes exceeds the {MAX_MESSAGE_BYTES}-byte limit")
    data = data if type(data) is bytes else bytes(data)
    try:
        body = _unpackb(data, raw=False, strict_map_key=True, use_list=True)
    except msgpack.ExtraData:
        raise TruncatedError("trailing bytes after the message") from None
    except (ValueError, TypeError, msgpack.UnpackException, RecursionError) as exc:
        raise TruncatedError(f"not a complete msgpack message: {type(exc).__name__}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - the contract: only ProtocolError escapes
        raise TruncatedError(f"undecodable bytes: {type(exc).__name__}") from None
    if not isinstance(body, dict):
        raise SchemaError(f"a message must be a msgpack map, got {type(body).__name__}")
    type_name = body.get("type")
    if not isinstance(type_name, str):
        raise SchemaError("message has no string 'type' field")
    if type_name not in MESSAGE_TYPES:
        raise UnknownTypeError(f"unknown message type {type_name!r}")
    version = body.get("v")
    if not (type(version) is list and len(version) == 2 and type(version[0]) is int
            and type(version[1]) is int) and (
            not isinstance(version, list) or len(version) != 2
            or not all(isinstance(x, int) and not isinstance(x, bool) for x in version)):
        raise VersionError(f"{type_name}: 'v' must be [major, minor], got {version!r}")
    if version[0] != SCHEMA_VERSION[0]:
        raise VersionError(f"{type_name}: schema major version {version[0]} is not supported "
                           f"(this side speaks {SCHEMA_VERSION[0]}.x)")
    _check_crc(data, body, version)
    return body


def decode(data: bytes | bytearray | memoryview, expect: type[M] | None = None) -> Message:
    """Decode wire bytes into a message (of type ``expect`` if given)."""
    try:
        body = unpack(data)
        cls = MESSAGE_TYPES[body["type"]]
        if expect is not None and cls is not expect:
            raise UnknownTypeError(f"expected {expect.TYPE}, got {cls.TYPE}")
        fast = _FAST_DECODE.get(cls)
        if fast is not None:
            msg = fast(body)
            if msg is not None:
                return msg
        return _build(cls, body)
    except ProtocolError:
        raise
    except Exception as exc:  # noqa: BLE001 - the contract: only ProtocolError escapes
        raise SchemaError(f"undecodable message: {type(exc).__name__}: {exc}") from None


def decode_as(data: bytes | bytearray | memoryview, expect: type[M]) -> M:
    """``decode`` narrowed to one message type (typed for callers)."""
    return decode(data, expect)  # type: ignore[return-value]


# -- fast paths for the per-tick messages -----------------------------------------------------
# SensorFrame and MuscleCommand cross the network once per limb per tick (and every observer
# decodes them again), so they skip the generic per-field dispatch. Encoding builds the same
# map in the same field order (same bytes; the golden fixtures pin this). Decoding handles
# only the happy path: it checks everything the generic decoder and the constructor check,
# and at the first doubt returns None so the generic path runs and raises its exact error.
# If a message's fields ever change, the fast path switches itself off (``_layout_ok``).

_SENSOR_FIELDS = ("limb", "seq", "t", "stamp_ns", "tension", "length", "joint_angle", "ref_length",
                  "base_seq")
_COMMAND_FIELDS = ("limb", "seq", "t", "stamp_ns", "ref_length", "frame_stamp_ns", "base_seq", "n_active")
_new = object.__new__


def _layout_ok(cls: type[Message], names: tuple[str, ...]) -> bool:
    return tuple(f.name for f in fields(cls)) == names  # type: ignore[arg-type]


def _f8(value: Any) -> bytes:
    return np.ascontiguousarray(value, dtype=_F8).tobytes()


def _require_limb_name(m: SensorFrame | MuscleCommand) -> None:
    if not is_name(m.limb):
        raise SchemaError(f"{m.TYPE}.limb must be a name (1-63 of a-z 0-9 _ -), got {m.limb!r}")


def _encode_sensor_frame(m: SensorFrame) -> bytes:
    _require_limb_name(m)
    return pack_body({"type": "SensorFrame", "v": list(SCHEMA_VERSION), "limb": m.limb, "seq": int(m.seq),
                      "t": float(m.t), "stamp_ns": int(m.stamp_ns), "tension": _f8(m.tension),
                      "length": _f8(m.length), "joint_angle": _f8(m.joint_angle),
                      "ref_length": _f8(m.ref_length), "base_seq": int(m.base_seq)})


def _encode_muscle_command(m: MuscleCommand) -> bytes:
    _require_limb_name(m)
    return pack_body({"type": "MuscleCommand", "v": list(SCHEMA_VERSION), "limb": m.limb,
                      "seq": int(m.seq), "t": float(m.t), "stamp_ns": int(m.stamp_ns),
                      "ref_length": _f8(m.ref_length), "frame_stamp_ns": int(m.frame_stamp_ns),
                      "base_seq": int(m.base_seq), "n_active": int(m.n_active)})


def _int_in(value: Any, lo: int) -> bool:
    return type(value) is int and lo <= value <= _INT64_MAX


def _arrays(blobs: tuple[Any, ...]) -> list[np.ndarray] | None:
    """The f8[] blobs as native, writable float64 arrays, or None if any is not valid.

    One copy for all of them (the arrays are disjoint slices of it): per array, a copy
    costs ~3 µs more on a tick's cold caches.
    """
    for b in blobs:
        if type(b) is not bytes or len(b) % 8 or len(b) > 8 * _MAX_ARRAY:
            return None
    joined = np.frombuffer(b"".join(blobs), dtype=_F8)
    if not all_finite(joined):  # one pass for all of them
        return None
    joined = joined.astype(np.float64)
    out, start = [], 0
    for b in blobs:
        end = start + (len(b) >> 3)
        out.append(joined[start:end])
        start = end
    return out


def _decode_sensor_frame(body: dict[str, Any]) -> SensorFrame | None:
    g = body.get
    limb, seq, t, stamp, base_seq = g("limb"), g("seq"), g("t"), g("stamp_ns"), g("base_seq", -1)
    if not (type(limb) is str and is_name(limb) and _int_in(seq, 0) and type(t) is float
            and math.isfinite(t) and _int_in(stamp, _INT64_MIN) and _int_in(base_seq, -1)):
        return None
    arrays = _arrays((g("tension"), g("length"), g("joint_angle"), g("ref_length")))
    if arrays is None:
        return None
    tension, length, joint_angle, ref_length = arrays
    if not len(tension) == len(length) == len(ref_length):
        return None
    msg = _new(SensorFrame)
    msg.__dict__.update(limb=limb, seq=seq, t=t, stamp_ns=stamp, tension=tension, length=length,
                        joint_angle=joint_angle, ref_length=ref_length, base_seq=base_seq)
    return msg


def _decode_muscle_command(body: dict[str, Any]) -> MuscleCommand | None:
    g = body.get
    limb, seq, t, stamp = g("limb"), g("seq"), g("t"), g("stamp_ns")
    frame_stamp, base_seq, n_active = g("frame_stamp_ns", 0), g("base_seq", -1), g("n_active", 0)
    if not (type(limb) is str and is_name(limb) and _int_in(seq, 0) and type(t) is float
            and math.isfinite(t) and _int_in(stamp, _INT64_MIN) and _int_in(frame_stamp, _INT64_MIN)
            and _int_in(base_seq, -1) and _int_in(n_active, 0)):
        return None
    arrays = _arrays((g("ref_length"),))
    if arrays is None:
        return None
    msg = _new(MuscleCommand)
    msg.__dict__.update(limb=limb, seq=seq, t=t, stamp_ns=stamp, ref_length=arrays[0],
                        frame_stamp_ns=frame_stamp, base_seq=base_seq, n_active=n_active)
    return msg


_FAST_ENCODE: dict[type, Any] = {}
_FAST_DECODE: dict[type, Any] = {}
if _layout_ok(SensorFrame, _SENSOR_FIELDS):
    _FAST_ENCODE[SensorFrame] = _encode_sensor_frame
    _FAST_DECODE[SensorFrame] = _decode_sensor_frame
if _layout_ok(MuscleCommand, _COMMAND_FIELDS):
    _FAST_ENCODE[MuscleCommand] = _encode_muscle_command
    _FAST_DECODE[MuscleCommand] = _decode_muscle_command

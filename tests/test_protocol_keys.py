"""Key expressions: build/parse round trips and refusal of invalid names."""
from __future__ import annotations

import pytest

from musclenet.protocol import keys
from musclenet.protocol.errors import KeyExprError, ProtocolError

ALL_STREAMS = sorted(keys.LIMB_STREAMS | keys.NODE_STREAMS)

BAD_NAMES = ["", "Left_arm", "left arm", "left/arm", "left*", "$x", "_left", "-left", "a" * 64,
             "left\n", "links_ä", "a.b", "a:b"]


def test_key_error_is_protocol_and_value_error() -> None:
    assert issubclass(KeyExprError, ProtocolError)
    assert issubclass(KeyExprError, ValueError)


@pytest.mark.parametrize("stream", ALL_STREAMS)
@pytest.mark.parametrize("limb", ["left_arm", "right_arm", "plant", "posture", "l2", "a" * 63])
def test_key_round_trip(limb: str, stream: str) -> None:
    expr = keys.key("musclenet", "musashi", limb, stream)
    assert expr == f"musclenet/musashi/{limb}/{stream}"
    parsed = keys.parse_key(expr)
    assert parsed == keys.Key("musclenet", "musashi", limb, stream)
    assert str(parsed) == expr


def test_stream_constants_are_the_documented_names() -> None:
    limb_streams = {"sensors", "command", "base", "reflex", "params", "params_set", "target", "events"}
    node_streams = {"info", "disturbance", "status", "events", "poses"}
    assert limb_streams == keys.LIMB_STREAMS
    assert node_streams == keys.NODE_STREAMS
    assert (keys.DEFAULT_ROOT, keys.DEFAULT_ROBOT) == ("musclenet", "musashi")


@pytest.mark.parametrize("segment", ["root", "robot", "limb", "stream"])
@pytest.mark.parametrize("bad", BAD_NAMES)
def test_key_rejects_bad_segment_and_names_it(segment: str, bad: str) -> None:
    parts = {"root": "musclenet", "robot": "musashi", "limb": "left_arm", "stream": "sensors"}
    parts[segment] = bad
    with pytest.raises(KeyExprError, match=rf"invalid {segment} "):
        keys.key(**parts)


@pytest.mark.parametrize("index,segment", list(enumerate(["root", "robot", "limb", "stream"])))
@pytest.mark.parametrize("bad", ["Bad", "*", "**", "$*", "x y"])
def test_parse_key_rejects_bad_segment_and_names_it(index: int, segment: str, bad: str) -> None:
    parts = ["musclenet", "musashi", "left_arm", "sensors"]
    parts[index] = bad
    with pytest.raises(KeyExprError, match=rf"invalid {segment} "):
        keys.parse_key("/".join(parts))


@pytest.mark.parametrize("expr", ["musclenet/musashi/left_arm", "musclenet/musashi/left_arm/sensors/x",
                                  "", "/musclenet/musashi/left_arm/sensors", "musclenet//left_arm/sensors"])
def test_parse_key_rejects_wrong_segment_count_or_empty(expr: str) -> None:
    with pytest.raises(KeyExprError):
        keys.parse_key(expr)


def test_alive_is_not_a_limb() -> None:
    with pytest.raises(KeyExprError, match="alive"):
        keys.key("musclenet", "musashi", "alive", "sensors")


@pytest.mark.parametrize("kind,name", [("limb", "left_arm"), ("plant", "plant"), ("posture", "posture"),
                                       ("recorder", "rec-1")])
def test_liveliness_round_trip(kind: str, name: str) -> None:
    expr = keys.liveliness_key("musclenet", "musashi", kind, name)
    assert expr == f"musclenet/musashi/alive/{kind}/{name}"
    assert keys.parse_liveliness_key(expr) == (kind, name)


@pytest.mark.parametrize("segment", ["root", "robot", "kind", "name"])
def test_liveliness_key_rejects_bad_segment(segment: str) -> None:
    parts = {"root": "musclenet", "robot": "musashi", "kind": "limb", "name": "left_arm"}
    parts[segment] = "Bad/Name"
    with pytest.raises(KeyExprError, match=rf"invalid {segment} "):
        keys.liveliness_key(**parts)


@pytest.mark.parametrize("expr,segment", [
    ("musclenet/musashi/alive/limb/*", "name"),
    ("musclenet/musashi/alive/**/left_arm", "kind"),
    ("musclenet/Musashi/alive/limb/left_arm", "robot"),
])
def test_parse_liveliness_key_validates_segments(expr: str, segment: str) -> None:
    with pytest.raises(KeyExprError, match=rf"invalid {segment} "):
        keys.parse_liveliness_key(expr)


@pytest.mark.parametrize("expr", ["musclenet/musashi/left_arm/sensors", "musclenet/musashi/alive/limb",
                                  "musclenet/musashi/alive/limb/left_arm/x"])
def test_parse_liveliness_key_rejects_non_tokens(expr: str) -> None:
    with pytest.raises(KeyExprError, match="liveliness"):
        keys.parse_liveliness_key(expr)


def test_validate_name_returns_name_and_uses_what() -> None:
    assert keys.validate_name("left_arm") == "left_arm"
    with pytest.raises(KeyExprError, match=r"invalid limb 'Left'"):
        keys.validate_name("Left", "limb")
    with pytest.raises(KeyExprError):
        keys.validate_name(3, "limb")  # type: ignore[arg-type]


def test_is_name() -> None:
    assert keys.is_name("a") and keys.is_name("0a-b_c") and keys.is_name("a" * 63)
    assert not any(keys.is_name(b) for b in BAD_NAMES)
    assert not keys.is_name(None) and not keys.is_name(b"abc")


def test_everything() -> None:
    assert keys.everything() == "musclenet/**"
    assert keys.everything("musclenet", "musashi") == "musclenet/musashi/**"
    with pytest.raises(KeyExprError, match="invalid robot"):
        keys.everything("musclenet", "*")
    with pytest.raises(KeyExprError, match="invalid root"):
        keys.everything("a/b")


def test_parse_key_remembers_only_valid_keys() -> None:
    good = "musclenet/musashi/left_arm/command"
    expected = keys.Key("musclenet", "musashi", "left_arm", "command")
    assert keys.parse_key(good) == keys.parse_key(good) == expected
    for _ in range(2):  # a refused key is refused every time, never remembered
        with pytest.raises(KeyExprError):
            keys.parse_key("musclenet/musashi/Left/command")

"""The protocol's exceptions. Decoding untrusted bytes raises only ``ProtocolError``s."""
from __future__ import annotations


class ProtocolError(ValueError):
    """Base of every protocol failure; the message says what was wrong."""


class KeyExprError(ProtocolError):
    """A name or key expression that is not a valid musclenet key."""


class TruncatedError(ProtocolError):
    """The bytes end before the message does (or are not msgpack at all)."""


class UnknownTypeError(ProtocolError):
    """The message's type name is not one this side knows."""


class VersionError(ProtocolError):
    """The message's schema major version is not one this side speaks."""


class SchemaError(ProtocolError):
    """A field is missing, of the wrong type, or out of its allowed range."""


class ArrayLengthError(SchemaError):
    """An array has the wrong number of elements (or a byte length not a multiple of 8)."""


class NonFiniteError(SchemaError):
    """A float field or array element is NaN or infinite."""


class IntegrityError(ProtocolError):
    """The message's ``crc`` does not match its bytes (or a 1.2+ message has none)."""

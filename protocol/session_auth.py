"""User/password identities on a Zenoh network: a node's credentials file, and saying why a
session did not open.

A credentials file holds one line ``user:password`` (the same line the router's
``transport/auth/usrpwd/dictionary_file`` holds for that user), so the password never sits on a
command line or in a shared config file. Zenoh reports a refused session and an unreachable
router with the same "Unable to connect" error; ``SessionOpenError`` tells them apart by
trying a plain TCP connection to each endpoint.
"""
from __future__ import annotations

import json
import re
import socket
from pathlib import Path

import zenoh

#: A user name as the deploy files use them (the node identities): no separators, no spaces.
_USER = re.compile(r"[A-Za-z0-9_.-]{1,64}")
#: The dictionary file splits each line at ':' and cannot hold a comment or surrounding space,
#: so a password is any run of printable non-space characters without ':'.
_PASSWORD = re.compile(r"[!-9;-~]{1,256}")
_USER_KEY = "transport/auth/usrpwd/user"


class CredentialsError(ValueError):
    """A credentials file is missing or not one ``user:password`` line."""


class SessionOpenError(zenoh.ZError):
    """``zenoh.open`` failed; the message says what was tried, as whom, and what answered."""


def read_credentials(path: Path) -> tuple[str, str]:
    """The ``(user, password)`` of a credentials file: one line ``user:password``."""
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as e:
        raise CredentialsError(f"credentials file {path}: cannot read it: {e.strerror}") from e
    lines = [line for line in text.splitlines() if line.strip()]
    user, sep, password = lines[0].partition(":") if len(lines) == 1 else ("", "", "")
    if not sep or not _USER.fullmatch(user) or not _PASSWORD.fullmatch(password):
        raise CredentialsError(
            f"credentials file {path}: expected one line 'user:password' (user of A-Z a-z 0-9 "
            f"_ . -, password of printable characters without spaces or ':'), found "
            f"{len(lines)} non-empty line(s)")  # never echo the content: it may be a password
    return user, password


def insert_credentials(config: zenoh.Config, path: Path) -> None:
    """Set ``transport/auth/usrpwd/{user,password}`` of ``config`` from a credentials file."""
    user, password = read_credentials(path)
    config.insert_json5(_USER_KEY, json.dumps(user))
    config.insert_json5("transport/auth/usrpwd/password", json.dumps(password))


def _reachable(endpoint: str, timeout: float = 0.5) -> bool | None:
    """Whether a TCP connection to a ``tcp/`` or ``tls/`` endpoint's host:port succeeds
    (None for other transports)."""
    proto, _, address = endpoint.partition("/")
    host, _, port = address.split("#")[0].rpartition(":")
    if proto not in ("tcp", "tls") or not port.isdigit():
        return None
    try:
        with socket.create_connection((host.strip("[]"), int(port)), timeout=timeout):
            return True
    except OSError:
        return False


def explain_open_failure(config: zenoh.Config, error: zenoh.ZError) -> SessionOpenError:
    """A ``SessionOpenError`` for a failed ``zenoh.open(config)``: as which user, and for each
    connect endpoint whether anything accepts TCP connections there (then it refused us)."""
    user = json.loads(config.get_json(_USER_KEY))
    who = f" as user {user!r}" if user else ""
    text = str(error).split(" at /")[0]  # Zenoh's text without its source location
    if "Unable to connect" not in text:
        return SessionOpenError(f"cannot open a Zenoh session{who}: {text}")
    endpoints = list(json.loads(config.get_json("connect/endpoints")) or [])
    refused = [ep for ep in endpoints if _reachable(ep)]
    if refused:
        hint = (f"{', '.join(refused)} accepts connections but refused the session: "
                + ("wrong user name or password, or the router's dictionary lacks this user"
                   if user else "it may require a user and password (--zenoh-credentials)")
                + ", or TLS was rejected")
    else:
        hint = f"no router reachable at {', '.join(endpoints) or '(no connect endpoint)'}"
    return SessionOpenError(f"cannot open a Zenoh session{who}: {hint} (Zenoh: {text})")

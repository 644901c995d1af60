"""The synchronizer's session token: generated, handed over privately, compared in constant time.

A token never travels on a command line (``/proc/PID/cmdline`` is readable by every user of
the host).  It is handed to a process either

* in the environment variable :data:`ENV_TOKEN` (``DDOUBLE_TOKEN``; ``/proc/PID/environ`` is
  readable by the same user only), or
* in a private file (mode 0600, owned by the user) named by :data:`ENV_TOKEN_FILE`
  (``DDOUBLE_TOKEN_FILE``) or given to :func:`read_token_file`.

``ddouble run`` generates one per session (:func:`generate`) and passes it to its children
in their environment.  :func:`from_env` is what a server or client falls back to when it
was given no token.
"""

from __future__ import annotations

import hmac
import os
import secrets
import stat
from pathlib import Path

#: Environment variable holding the token itself.
ENV_TOKEN = "DDOUBLE_TOKEN"
#: Environment variable naming a private file that holds the token.
ENV_TOKEN_FILE = "DDOUBLE_TOKEN_FILE"
#: Bytes of randomness in a generated token (256 bits: not guessable at any rate).
TOKEN_BYTES = 32
#: Longest token accepted (the protocol's text limit is larger; a token needs no more).
MAX_TOKEN_CHARS = 256


class TokenError(ValueError):
    """A token file is missing, empty or readable by others."""


def generate() -> str:
    """A fresh random token (URL-safe text, 256 bits)."""
    return secrets.token_urlsafe(TOKEN_BYTES)


def matches(given: str, expected: str) -> bool:
    """Constant-time comparison (``hmac.compare_digest``) of two tokens.

    An empty ``expected`` matches nothing: "no token configured" never authenticates.
    """
    if not expected:
        return False
    return hmac.compare_digest(given.encode("utf-8"), expected.encode("utf-8"))


def write_token_file(path: str | Path, token: str) -> Path:
    """Write ``token`` to a new file readable by its owner only (0600); refuses to
    overwrite an existing file (another user could have planted it)."""
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w") as f:
        f.write(token + "\n")
    return path


def read_token_file(path: str | Path) -> str:
    """The token in ``path``; refuses a file that group or others may read or write."""
    path = Path(path)
    try:
        st = path.stat()
    except OSError as exc:
        raise TokenError(f"cannot read the token file {path}: {exc.strerror}") from None
    if stat.S_ISDIR(st.st_mode):
        raise TokenError(f"token file {path} is a directory: give the file in it")
    if st.st_mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise TokenError(
            f"token file {path} is accessible by others (mode {stat.S_IMODE(st.st_mode):o}): "
            "chmod 600 it"
        )
    try:
        token = path.read_text(encoding="utf-8").strip()
    except UnicodeDecodeError:
        raise TokenError(f"token file {path} is not text (a token is UTF-8 text)") from None
    except OSError as exc:
        raise TokenError(f"cannot read the token file {path}: {exc.strerror}") from None
    if not token:
        raise TokenError(f"token file {path} is empty")
    if len(token) > MAX_TOKEN_CHARS:
        raise TokenError(f"token in {path} is longer than {MAX_TOKEN_CHARS} characters")
    return token


def from_env(environ: dict[str, str] | None = None) -> str:
    """The token handed over in the environment ("" when none): ``DDOUBLE_TOKEN``, else the
    file named by ``DDOUBLE_TOKEN_FILE``."""
    env = os.environ if environ is None else environ
    token = env.get(ENV_TOKEN, "").strip()
    if token:
        return token
    file = env.get(ENV_TOKEN_FILE, "").strip()
    return read_token_file(file) if file else ""


def resolve(explicit: str = "", token_file: str | Path | None = None) -> str:
    """An explicit token, else the one in ``token_file``, else :func:`from_env`."""
    if explicit:
        return explicit
    if token_file:
        return read_token_file(token_file)
    return from_env()

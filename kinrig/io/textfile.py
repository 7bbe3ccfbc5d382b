"""Reading an input text file, the one way every kinrig reader does it.

Text is UTF-8. A byte-order mark (Windows editors write one) is dropped and CRLF or CR line ends become ``\\n``,
so a file saved on any system reads the same. Every way it can fail is an :class:`~kinrig.core.errors.InputError`
(or the subclass the caller names, :class:`~kinrig.core.errors.BundleError` for a rig bundle) naming the file, and
for bytes that are not UTF-8 the line they are on.
"""

from __future__ import annotations

import math
from pathlib import Path

from kinrig.core.errors import InputError


def decode_text(data: bytes, path: Path, what: str, error: type[InputError] = InputError) -> str:
    """``data`` as text: UTF-8 with an optional BOM, line ends made ``\\n``; ``error`` (file:line) if not UTF-8."""
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        line = data.count(b"\n", 0, err.start) + 1
        byte = data[err.start : err.start + 1].hex()
        raise error(path, f"{what} is not UTF-8 text (byte 0x{byte})", line) from None
    return text.replace("\r\n", "\n").replace("\r", "\n")


def read_text(path: Path, what: str, error: type[InputError] = InputError) -> str:
    """The text of ``path`` (see :func:`decode_text`); ``what`` names the file's role in errors."""
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        raise error(path, f"{what} not found") from None
    except IsADirectoryError:
        raise error(path, f"{what} is a directory, not a file") from None
    except OSError as err:
        raise error(path, f"cannot read {what}: {err.strerror}") from None
    except ValueError as err:  # for example a NUL byte in the file name
        raise error(path, f"cannot open {what}: {err}") from None
    return decode_text(data, path, what, error)


def finite_number(token: str, what: str, path: Path, line: int | None, error: type[InputError] = InputError) -> float:
    """``float(token)`` if it is a finite number; else ``error`` ``path:line: what: 'token' is not a number``
    (or ``is not finite``)."""
    try:
        value = float(token)
    except ValueError:
        raise error(path, f"{what}: {token!r} is not a number", line) from None
    if not math.isfinite(value):
        raise error(path, f"{what}: {token!r} is not finite", line)
    return value


def is_number(token: str) -> bool:
    """Whether ``float(token)`` reads it: for naming the first bad cell after a vectorised parse failed."""
    try:
        float(token)
    except ValueError:
        return False
    return True

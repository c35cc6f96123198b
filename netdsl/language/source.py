"""Reading a model file as text: one place for the file's errors (cannot read; not UTF-8)."""

from __future__ import annotations

from pathlib import Path

from netdsl.errors import ModelError


def read_utf8(path: str | Path) -> str:
    """The text of a model file; bytes that are not UTF-8 are one error naming their line,
    column and byte offset (the line itself is not echoed: it is not printable text)."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise ModelError(f"cannot read model file: {err.strerror}", file=str(path)) from None
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        start = data.rfind(b"\n", 0, err.start) + 1
        column = len(data[start:err.start].decode("utf-8", errors="replace")) + 1
        raise ModelError(f"the file is not UTF-8 text (byte 0x{data[err.start]:02x} at byte "
                         f"offset {err.start} cannot be decoded)", file=str(path),
                         line=data.count(b"\n", 0, err.start) + 1, column=column,
                         hint="save the file as UTF-8 (plain ASCII is UTF-8)") from None

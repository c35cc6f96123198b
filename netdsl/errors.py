"""Error types. Every user-facing failure is a NetdslError carrying where it happened."""

from __future__ import annotations

from dataclasses import dataclass


class NetdslError(Exception):
    """Base of all errors netdsl reports to a user (the CLI prints them without a traceback)."""


class ModelError(NetdslError):
    """A problem in a `.net` model, located by file, line and column when known.

    `source_line` is the text of the offending line; the message then shows it with a caret.
    A value the model refuses names in `overrides` the overridden parameters it reads
    (``--set``, a scene's [parameters], ``params=``), and `without_override` is the (message,
    hint) without the generic note on them, for a caller that says where each was set.
    """

    overrides: tuple[str, ...] = ()
    without_override: tuple[str, str | None] | None = None

    def __init__(self, message: str, *, file: str | None = None, line: int | None = None,
                 column: int | None = None, source_line: str | None = None,
                 hint: str | None = None):
        self.message, self.file, self.line, self.column = message, file, line, column
        self.source_line, self.hint = source_line, hint
        super().__init__(self._render())

    def _render(self) -> str:
        where = self.file or "<model>"
        if self.line is not None:
            where += f":{self.line}"
            if self.column is not None:
                where += f":{self.column}"
        text = f"{where}: error: {self.message}"
        if self.source_line is not None:
            line = self.source_line.rstrip("\n")
            text += "\n    " + _printable(line)
            if self.column is not None:
                text += "\n    " + " " * len(_printable(line[:self.column - 1])) + "^"
        if self.hint:
            text += f"\n  hint: {self.hint}"
        return text


def _printable(text: str) -> str:
    """`text` with control characters escaped (an ESC in a file never reaches the terminal)."""
    return "".join(c if c.isprintable() or c == "\t" else c.encode("unicode_escape").decode()
                   for c in text)


class NetSyntaxError(ModelError):
    """The text of a `.net` file does not follow the grammar."""


class SceneError(NetdslError):
    """A scene (TOML) problem; `key` is the dotted path of the offending entry."""

    def __init__(self, message: str, *, file: str | None = None, key: str | None = None):
        self.file, self.key = file, key
        where = file or "<scene>"
        if key:
            where += f": [{key}]"
        super().__init__(f"{where}: error: {message}")


class SolverError(NetdslError):
    """A numerical solve failed (no convergence, invalid state such as theta <= 0)."""


class Interrupted(NetdslError):
    """A run was stopped by a signal; every file written before it is complete.

    ``signum`` is the signal (SIGTERM or SIGINT); the command exits with 128 + signum."""

    def __init__(self, message: str, signum: int = 15):
        self.signum = signum
        super().__init__(message)


class PathError(NetdslError):
    """A file or folder named by the user cannot be read or written: the path and the
    operating system's reason."""

    def __init__(self, path, reason: str, *, what: str = "cannot write", hint: str | None = None):
        self.path, self.reason = str(path), reason
        text = f"{path}: error: {what}: {reason}"
        if hint:
            text += f"\n  hint: {hint}"
        super().__init__(text)

    @classmethod
    def from_os(cls, path, err: OSError, what: str = "cannot write", hint: str | None = None):
        reason = err.strerror or str(err)
        return cls(path if path is not None else err.filename, reason, what=what, hint=hint)


class ModelWarning(UserWarning):
    """Suspicious but legal model content (e.g. a species that is never produced or consumed)."""


@dataclass(frozen=True)
class Location:
    """Where a model item was written (1-based line and column)."""

    file: str | None = None
    line: int | None = None
    column: int | None = None
    text: str | None = None

    def error(self, message: str, hint: str | None = None) -> ModelError:
        return ModelError(message, file=self.file, line=self.line, column=self.column,
                          source_line=self.text, hint=hint)


NOWHERE = Location()


def finite_number(value, what: str) -> float:
    """A user's value as a finite float; a NetdslError naming `what` otherwise (a bool, text
    that is not a number, nan or inf)."""
    import math
    if isinstance(value, bool):
        raise NetdslError(f"{what}: expected a number, got {value!r}")
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise NetdslError(f"{what}: expected a number, got {value!r}") from None
    if not math.isfinite(x):
        raise NetdslError(f"{what}: expected a finite number, got {value!r}")
    return x

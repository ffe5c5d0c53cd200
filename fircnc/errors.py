"""The one exception type for bad user input: it always names where the problem is."""

from __future__ import annotations


class FircncError(Exception):
    """Bad input. ``str()`` gives one line: ``file:line: message`` or ``file: key: message``.

    ``where`` is the file (or program/machine name); ``line`` the 1-based line number if known;
    ``key`` the machine-file key (dotted path) if the error is about a key.
    """

    def __init__(self, message: str, where: str = "", line: int | None = None, key: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.where = where
        self.line = line
        self.key = key

    def __str__(self) -> str:
        parts = []
        if self.where:
            parts.append(self.where if self.line is None else f"{self.where}:{self.line}")
        if self.key:
            parts.append(self.key)
        parts.append(self.message)
        return ": ".join(parts)

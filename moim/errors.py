"""Errors that reach users: each names the file (or thing) and the problem."""

from __future__ import annotations

from pathlib import Path


class MoimError(Exception):
    """Base class for errors the command line prints without a traceback."""


class InputError(MoimError):
    """A user-supplied file is missing, unreadable or malformed."""

    def __init__(self, path: str | Path | None, problem: str):
        self.path = None if path is None else Path(path)
        self.problem = problem
        where = f"{self.path}: " if self.path is not None else ""
        super().__init__(f"{where}{problem}")


class ConfigError(MoimError):
    """A configuration key or value is invalid."""


class UnknownNameError(MoimError, KeyError):
    """A name looked up in a registry does not exist; the message lists the valid ones."""

    def __init__(self, kind: str, name: str, known: list[str] | tuple[str, ...]):
        self.kind, self.name, self.known = kind, name, sorted(known)
        super().__init__(f"unknown {kind} {name!r}; known: {', '.join(self.known) or '(none)'}")

    def __str__(self) -> str:  # KeyError would quote the message
        return self.args[0]

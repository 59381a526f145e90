"""Errors a user can cause, each rendered as one line naming the file and the place, told apart
from the errors only a bug can cause.

Every layer raises `InputError` for bad input; the command line turns it into that one line and
exit code 2; a `DesignCheckFailed` is one line and exit code 1. `InternalError` is a broken
invariant inside plcnet (the engine asked to fire what is not fireable, a promised part that lost
its places): never the user's mistake. The command line
prints any such error, and anything else that escapes, as one "internal error" line, exit code 3,
with the traceback under `plcnet --debug`.
"""

from __future__ import annotations


class InputError(Exception):
    """Bad input: a malformed file, an unknown name, a frame or recording that cannot be used."""

    def __init__(
        self, message: str, file: str | None = None, where: str | None = None, rule: str | None = None
    ) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.where = where
        self.rule = rule  # the rule of the rule book it breaks (docs/design.md, "The rule book")

    def located(self, file: str | None = None, where: str | None = None) -> InputError:
        """The same error with the file and place filled in where they were still unknown."""
        return InputError(self.message, self.file or file, self.where or where, self.rule)

    def relocated(self, file: str | None, where: str | None, prefix: str = "") -> InputError:
        """The error at the user's line, its old place (a library file) kept as context.

        A library net is written once for every cell, so a mistake it reveals is the cell's:
        "cell.yaml:40:7: operation 'x': <what> (cells/library/move.yaml:9:5)".
        """
        old = ":".join(part for part in (self.file, self.where) if part)
        context = f" ({old})" if old and old != ":".join(p for p in (file, where) if p) else ""
        return InputError(f"{prefix}{self.message}{context}", file, where, self.rule)

    def __str__(self) -> str:
        prefix = ":".join(part for part in (self.file, self.where) if part)
        text = f"{self.message} [rule {self.rule}]" if self.rule else self.message
        return f"{prefix}: {text}" if prefix else text


class NetError(InputError):
    """A net that breaks the model's rules (a duplicate or unknown place, a bad weight, ...)."""


class DesignCheckFailed(Exception):
    """A well-formed cell whose design fails one of its checks (a refinement that breaks safeness
    or liveness): not bad input (exit 2) but a failed check (exit 1)."""


class InternalError(Exception):
    """A broken invariant inside plcnet: a bug, whatever the input was."""


class EngineError(InternalError):
    """The engine asked to change a marking against the axioms (fire what is not fireable, put a
    second token, take a token that is not there): its caller broke the engine's contract."""

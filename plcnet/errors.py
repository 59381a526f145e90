"""Errors a user can cause, each rendered as one line naming the file and the place.

Every layer raises `InputError` for bad input; the command line turns it into that one line and
exit code 2. Anything else escaping is a bug in plcnet, not the user's mistake.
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
    """A net that breaks the model's rules (a second token in a place, an unknown place, ...)."""

"""Errors a user can cause, each rendered as one line naming the file and the place.

Every layer raises `InputError` for bad input; the command line turns it into that one line and
exit code 2. Anything else escaping is a bug in plcnet, not the user's mistake.
"""

from __future__ import annotations


class InputError(Exception):
    """Bad input: a malformed file, an unknown name, a frame or recording that cannot be used."""

    def __init__(self, message: str, file: str | None = None, where: str | None = None) -> None:
        super().__init__(message)
        self.message = message
        self.file = file
        self.where = where

    def located(self, file: str | None = None, where: str | None = None) -> InputError:
        """The same error with the file and place filled in where they were still unknown."""
        return InputError(self.message, self.file or file, self.where or where)

    def __str__(self) -> str:
        prefix = ":".join(part for part in (self.file, self.where) if part)
        return f"{prefix}: {self.message}" if prefix else self.message


class NetError(InputError):
    """A net that breaks the model's rules (a second token in a place, an unknown place, ...)."""

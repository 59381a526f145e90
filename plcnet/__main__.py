"""`python -m plcnet` is the same as the `plcnet` command."""

from plcnet.cli import console

console()

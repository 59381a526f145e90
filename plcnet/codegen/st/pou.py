"""A function block as data: its variable blocks and its body, written as ST text.

One model feeds both outputs: the `.st` file (declarations and body in IEC 61131-3 syntax) and
the PLCopen XML project (the same declarations as XML, the body as ST text), so the two cannot
disagree about an interface.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from plcnet.codegen.st.names import comment


class Section(Enum):
    """A variable block, with its ST keyword and its PLCopen XML element."""

    INPUT = ("VAR_INPUT", "inputVars")
    OUTPUT = ("VAR_OUTPUT", "outputVars")
    LOCAL = ("VAR", "localVars")
    TEMP = ("VAR_TEMP", "tempVars")

    @property
    def keyword(self) -> str:
        return self.value[0]

    @property
    def xml(self) -> str:
        return self.value[1]


@dataclass(frozen=True)
class Var:
    """One declaration: identifier, elementary type, initial value (ST literal) and comment."""

    name: str
    type: str
    init: str | None = None
    doc: str = ""


@dataclass(frozen=True)
class VarBlock:
    section: Section
    variables: tuple[Var, ...]
    retain: bool = False
    doc: str = ""


@dataclass(frozen=True)
class FunctionBlock:
    """A POU of type FUNCTION_BLOCK: `body` is ST statements, one per line."""

    name: str
    doc: str
    blocks: tuple[VarBlock, ...]
    body: tuple[str, ...]

    def variables(self, section: Section) -> tuple[Var, ...]:
        return tuple(v for b in self.blocks if b.section is section for v in b.variables)

    @property
    def body_text(self) -> str:
        return "\n".join(self.body) + "\n"

    def st_text(self) -> str:
        """The whole POU as an IEC 61131-3 ST source."""
        lines = [f"FUNCTION_BLOCK {self.name}"]
        lines += [f"(* {comment(line)} *)" for line in self.doc.splitlines() if line.strip()]
        for block in self.blocks:
            if not block.variables:
                continue
            if block.doc:
                lines.append(f"(* {comment(block.doc)} *)")
            lines.append(block.section.keyword + (" RETAIN" if block.retain else ""))
            for var in block.variables:
                init = f" := {var.init}" if var.init is not None else ""
                note = f" (* {comment(var.doc)} *)" if var.doc else ""
                lines.append(f"    {var.name} : {var.type}{init};{note}")
            lines.append("END_VAR")
        lines += self.body
        lines.append("END_FUNCTION_BLOCK")
        return "\n".join(lines) + "\n"

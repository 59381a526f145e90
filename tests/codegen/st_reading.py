"""Reading generated Structured Text back in tests: the tree-sitter IEC 61131-3 grammar's syntax
tree, the declarations with their comments, and a small interpreter for the statements plcnet
writes (assignments, IF, FOR, CASE, RETURN over BOOL and integer expressions), so a test can run a
function block scan by scan beside plcnet's own engine and protocol objects.
"""

from __future__ import annotations

import ast
import contextlib
import re
from collections import Counter
from dataclasses import dataclass
from typing import Any

import tree_sitter_iec61131_3_st
from tree_sitter import Language, Node, Parser

PARSER = Parser(Language(tree_sitter_iec61131_3_st.language()))


@dataclass(frozen=True)
class Decl:
    name: str
    type: str
    section: str
    retain: bool
    init: str | None
    doc: str


def text(node: Node) -> str:
    return node.text.decode("utf-8")


def parse_block(source: str) -> tuple[str, Node]:
    """The one FUNCTION_BLOCK of `source`: its name and node; a syntax error fails the test."""
    tree = PARSER.parse(source.encode("utf-8"))
    assert not tree.root_node.has_error, f"syntax error near {first_error(tree.root_node)}"
    blocks = [n for n in tree.root_node.children if n.type == "function_block_declaration"]
    assert len(blocks) == 1
    name = next(c for c in blocks[0].children if c.type == "identifier")
    return text(name), blocks[0]


def first_error(node: Node) -> str:
    if node.type == "ERROR" or node.is_missing:
        return f"line {node.start_point[0] + 1}: {text(node)[:40]!r}"
    for child in node.children:
        if child.has_error:
            return first_error(child)
    return "?"


def declarations(block: Node) -> list[Decl]:
    out = []
    for section in block.children:
        if not section.type.startswith("var"):
            continue
        keyword = text(section.children[0])
        retain = any(c.type == "var_qualifier_list" and "RETAIN" in text(c).upper() for c in section.children)
        children = section.children
        for i, decl in enumerate(children):
            if decl.type != "variable_declaration":
                continue
            after = children[i + 1] if i + 1 < len(children) else None
            doc = ""
            if after is not None and after.type == "comment" and after.start_point[0] == decl.end_point[0]:
                doc = text(after)[2:-2].strip()
            names = [text(c) for c in decl.children_by_field_name("names")]
            kind = text(decl.child_by_field_name("type"))
            init = decl.child_by_field_name("value") or decl.child_by_field_name("initial_value")
            for name in names:
                out.append(Decl(name, kind, keyword, retain, text(init) if init else None, doc))
    return out


def assigned_true(block: Node) -> Counter[str]:
    """How often each variable is set TRUE anywhere in the body."""
    found: Counter[str] = Counter()
    stack = [block]
    while stack:
        node = stack.pop()
        if node.type == "assignment_statement":
            left, right = node.child_by_field_name("left"), node.child_by_field_name("right")
            if left is not None and right is not None and text(right).upper() == "TRUE":
                found[text(left)] += 1
        stack.extend(node.children)
    return found


def quoted(doc: str, prefix: str) -> str | None:
    """The net name quoted after `prefix` in a declaration's comment."""
    match = re.match(re.escape(prefix) + r" ('(?:[^'\\]|\\.)*'|\"(?:[^\"\\]|\\.)*\")", doc)
    return ast.literal_eval(match.group(1)) if match else None




class _Return(Exception):
    """RETURN: the rest of the call is skipped."""


_DEFAULTS = {"BOOL": False}
_BINARY = {
    "AND": lambda a, b: a and b, "OR": lambda a, b: a or b, "XOR": lambda a, b: a != b,
    "=": lambda a, b: a == b, "<>": lambda a, b: a != b, "<": lambda a, b: a < b,
    ">": lambda a, b: a > b, "<=": lambda a, b: a <= b, ">=": lambda a, b: a >= b,
    "+": lambda a, b: a + b, "-": lambda a, b: a - b, "*": lambda a, b: a * b,
    "MOD": lambda a, b: a % b,
}


def _value(kind: str, literal: str | None) -> bool | int:
    if literal is None:
        return _DEFAULTS.get(kind, 0)
    if kind == "BOOL":
        return literal.upper() == "TRUE"
    return int(literal)


class Instance:
    """One instance of a function block: its variables keep their values from call to call."""

    def __init__(self, source: str) -> None:
        self.name, block = parse_block(source)
        self.decls = {d.name: d for d in declarations(block)}
        self.vars: dict[str, bool | int] = {n: _value(d.type, d.init) for n, d in self.decls.items()}
        self.body = [c for c in block.children if c.is_named and c.type not in
                     ("identifier", "comment") and not c.type.startswith("var")]

    def names(self, section: str) -> list[str]:
        return [n for n, d in self.decls.items() if d.section == section]

    def call(self, **inputs: bool | int) -> None:
        """One call: inputs set (the rest keep their values), temporaries fresh, the body run."""
        for name, value in inputs.items():
            assert self.decls[name].section == "VAR_INPUT", name
            self.vars[name] = value
        for name, d in self.decls.items():
            if d.section == "VAR_TEMP":
                self.vars[name] = _value(d.type, None)
        with contextlib.suppress(_Return):
            self._run(self.body)

    def __getitem__(self, name: str) -> Any:
        return self.vars[name]

    # -- statements ---------------------------------------------------------------------------

    def _run(self, statements: list[Node]) -> None:
        for node in statements:
            self._statement(node)

    def _statement(self, node: Node) -> None:
        kind = node.type
        if kind in ("empty_statement", "comment"):
            return
        if kind == "assignment_statement":
            target = text(node.child_by_field_name("left"))
            assert target in self.vars, f"undeclared {target}"
            self.vars[target] = self._eval(node.child_by_field_name("right"))
        elif kind == "if_statement":
            if self._eval(node.child_by_field_name("condition")):
                self._run(node.children_by_field_name("consequence"))
                return
            for clause in node.children:
                if clause.type == "elsif_clause" and self._eval(clause.child_by_field_name("condition")):
                    self._run(clause.children_by_field_name("body"))
                    return
                if clause.type == "else_clause":
                    self._run(clause.children_by_field_name("body"))
                    return
        elif kind == "for_statement":
            control = text(node.child_by_field_name("control"))
            start = self._eval(node.child_by_field_name("start"))
            end = self._eval(node.child_by_field_name("end"))
            for i in range(start, end + 1):
                self.vars[control] = i
                self._run(node.children_by_field_name("body"))
        elif kind == "case_statement":
            subject = self._eval(node.child_by_field_name("subject"))
            for clause in node.children:
                if clause.type != "case_clause":
                    continue
                values = [int(text(v)) for c in clause.children if c.type == "case_value" for v in c.children
                          if v.type == "integer_literal"]
                if subject in values:
                    self._run(clause.children_by_field_name("body"))
                    return
        elif kind == "return_statement":
            raise _Return
        else:
            raise AssertionError(f"statement {kind} at line {node.start_point[0] + 1} not interpreted")

    def _eval(self, node: Node) -> Any:
        kind = node.type
        if kind == "identifier":
            return self.vars[text(node)]
        if kind == "integer_literal":
            return int(text(node))
        if kind == "boolean_literal":
            return text(node).upper() == "TRUE"
        if kind == "parenthesized_expression":
            return self._eval(next(c for c in node.children if c.is_named))
        if kind == "unary_expression":
            operand = self._eval(node.child_by_field_name("operand"))
            operator = text(node.child_by_field_name("operator")).upper()
            return (not operand) if operator == "NOT" else -operand
        if kind == "binary_expression":
            operator = text(node.child_by_field_name("operator")).upper()
            left = self._eval(node.child_by_field_name("left"))
            right = self._eval(node.child_by_field_name("right"))
            return _BINARY[operator](left, right)
        raise AssertionError(f"expression {kind} at line {node.start_point[0] + 1} not interpreted")

"""A PLCopen TC6 XML (v2.01) project holding the generated function blocks.

The interface of each POU is the same declarations as its `.st` file, as XML; the body is the same
ST text. Element order follows the TC6 v2.01 schema (it is a sequence almost everywhere), which
the tests check against the schema itself.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Iterable

from plcnet.codegen.st.pou import FunctionBlock, Var, VarBlock

NS = "http://www.plcopen.org/xml/tc6_0201"
XHTML = "http://www.w3.org/1999/xhtml"


def _el(parent: ET.Element, tag: str, **attrs: str) -> ET.Element:
    return ET.SubElement(parent, f"{{{NS}}}{tag}", attrs)


def _text(parent: ET.Element, tag: str, text: str) -> None:
    """A formattedText element: one XHTML paragraph holding `text`."""
    holder = _el(parent, tag)
    ET.SubElement(holder, f"{{{XHTML}}}p").text = text


def _variable(parent: ET.Element, var: Var) -> None:
    element = _el(parent, "variable", name=var.name)
    _el(_el(element, "type"), var.type)
    if var.init is not None:
        _el(_el(element, "initialValue"), "simpleValue", value=var.init)
    if var.doc:
        _text(element, "documentation", var.doc)


def _var_list(parent: ET.Element, block: VarBlock) -> None:
    attrs = {"retain": "true"} if block.retain else {}
    element = _el(parent, block.section.xml, **attrs)
    for var in block.variables:
        _variable(element, var)
    if block.doc:
        _text(element, "documentation", block.doc)


def project_xml(name: str, blocks: Iterable[FunctionBlock], *, version: str, created: str,
                description: str) -> bytes:
    """The project as UTF-8 XML; `created` is an xsd:dateTime."""
    ET.register_namespace("", NS)
    ET.register_namespace("xhtml", XHTML)
    root = ET.Element(f"{{{NS}}}project")
    _el(root, "fileHeader", companyName="plcnet", productName="plcnet", productVersion=version,
        creationDateTime=created, contentDescription=description)
    header = _el(root, "contentHeader", name=name)
    _el(header, "Comment").text = description
    coordinates = _el(header, "coordinateInfo")
    for language in ("fbd", "ld", "sfc"):
        _el(_el(coordinates, language), "scaling", x="1", y="1")
    types = _el(root, "types")
    _el(types, "dataTypes")
    pous = _el(types, "pous")
    for block in blocks:
        pou = _el(pous, "pou", name=block.name, pouType="functionBlock")
        interface = _el(pou, "interface")
        for var_block in block.blocks:
            if var_block.variables:
                _var_list(interface, var_block)
        _text(_el(pou, "body"), "ST", block.body_text)
        _text(pou, "documentation", block.doc)
    _el(_el(root, "instances"), "configurations")
    ET.indent(root)
    return ET.tostring(root, encoding="utf-8", xml_declaration=True)

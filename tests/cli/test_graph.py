"""`plcnet graph NET -o FILE.svg|FILE.dot` on the command line."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import plcnet.cli.graph as graph_cli
from plcnet.cli import main
from plcnet.net.formats import load_net, save_net

ROOT = Path(__file__).resolve().parents[2]
TABLE1 = ROOT / "cells" / "paper" / "table1.yaml"
SVG = "{http://www.w3.org/2000/svg}"


def one_line_error(capsys: pytest.CaptureFixture[str]) -> str:
    err = capsys.readouterr().err
    assert err.endswith("\n") and err.count("\n") == 1 and "Traceback" not in err
    return err


def test_svg_of_the_paper_net(tmp_path: Path) -> None:
    out = tmp_path / "table1.svg"
    assert main(["graph", str(TABLE1), "-o", str(out)]) == 0
    root = ET.fromstring(out.read_text())
    kinds = [g.get("class") for g in root.iter(f"{SVG}g")]
    assert kinds.count("place") == 9 and kinds.count("transition") == 6
    assert root.findtext(f"{SVG}title") == "paper-table1"


def test_dot_of_a_pnml_net_with_a_title(tmp_path: Path) -> None:
    net_file = tmp_path / "net.pnml"
    save_net(load_net(TABLE1), net_file)
    out = tmp_path / "net.DOT"
    assert main(["graph", str(net_file), "-o", str(out), "--title", "Table 1"]) == 0
    text = out.read_text()
    assert text.count("[shape=circle") == 9 and text.count("[shape=box") == 6
    assert 'label="Table 1"' in text


def test_unknown_suffix_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "net.png"
    assert main(["graph", str(TABLE1), "-o", str(out)]) == 2
    err = one_line_error(capsys)
    assert str(out) in err and "'.png'" in err and ".svg" in err
    assert not out.exists()


def test_output_is_required(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as info:
        main(["graph", str(TABLE1)])
    assert info.value.code == 2
    assert "-o" in capsys.readouterr().err


def test_level_is_for_cell_files_only(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["graph", str(TABLE1), "-o", str(tmp_path / "a.svg"), "--level", "local"]) == 2
    err = one_line_error(capsys)
    assert str(TABLE1) in err and "--level local" in err and "cell" in err


def test_bad_net_file_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bad = tmp_path / "bad.pnml"
    bad.write_text('<pnml><net id="n" type="ptnet"><page id="p">\n<place id="a"/><place id="b"/>\n'
                   '<arc id="ab" source="a" target="b"/></page></net></pnml>')
    assert main(["graph", str(bad), "-o", str(tmp_path / "bad.svg")]) == 2
    err = one_line_error(capsys)
    assert f"{bad}:3:" in err and "'ab'" in err


def test_unwritable_output_is_bad_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "missing" / "a.svg"
    assert main(["graph", str(TABLE1), "-o", str(out)]) == 2
    assert str(out) in one_line_error(capsys)


def test_cell_files_go_to_the_design_hook(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    cell = tmp_path / "cell.yaml"
    cell.write_text("name: c\nmachines: {R: {kind: robot, node: 3}}\n")
    calls = []

    def fake(path: str, level: str | None, renderer, title: str | None) -> str:
        calls.append((path, level, renderer, title))
        return "<svg/>"

    monkeypatch.setattr(graph_cli, "render_cell", fake)
    out = tmp_path / "cell.svg"
    assert main(["graph", str(cell), "-o", str(out), "--level", "detailed"]) == 0
    assert calls == [(str(cell), "detailed", graph_cli.render_svg, None)]
    assert out.read_text() == "<svg/>"
    monkeypatch.undo()
    assert main(["graph", str(cell), "-o", str(out)]) in (0, 2)  # the real hook answers cleanly
    assert "Traceback" not in capsys.readouterr().err

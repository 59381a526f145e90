"""A cell file with other timings, for tests that run a cell in real time and cannot wait for it."""

from __future__ import annotations

import re
from pathlib import Path


def cell_copy(source: Path, folder: Path, scale: float = 1.0, scan_ms: float | None = None) -> Path:
    """`source` with every firmware timing × `scale` and every scan cycle `scan_ms`, in `folder`.

    The library is found next to the cell file, so the copy points at the original library.
    """
    text = source.read_text(encoding="utf-8")

    def timing(match: re.Match[str]) -> str:
        return f"{match.group(1)}: {float(match.group(2)) * scale:g}"

    text = re.sub(r"(\w+_s): ([0-9.]+)", timing, text)
    if scan_ms is not None:
        text = re.sub(r"scan_ms: [0-9.]+", f"scan_ms: {scan_ms:g}", text)
        text = re.sub(r"(\n    node: \d+)", rf"\1\n    scan_ms: {scan_ms:g}", text)
    text += f"\nlibrary: {(source.parent / 'library').as_posix()}\n"
    path = folder / source.name
    path.write_text(text, encoding="utf-8")
    return path

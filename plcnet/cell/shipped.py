"""Where the folders shipped with plcnet are: `dbc/` (the kinds' and the coordination messages)
and `cells/` (the example cells and the subtask library generated cells use).

In a checkout (and an editable install) they are the repository's own, beside the `plcnet`
package. A wheel installs copies of them under the environment's data folder, in `share/plcnet/`
(see `[tool.setuptools.data-files]` in pyproject.toml), where an installed plcnet finds them.
"""

from __future__ import annotations

import sysconfig
from pathlib import Path


def shipped_folder(name: str) -> Path:
    """The shipped folder `name` ("dbc", "cells/library"): the checkout's, else the installed copy
    (which may be missing too: then the caller's error names the path it looked at)."""
    beside = Path(__file__).resolve().parents[2] / name
    if beside.is_dir():
        return beside
    installed = Path(sysconfig.get_path("data")) / "share" / "plcnet" / name
    return installed if installed.is_dir() else beside

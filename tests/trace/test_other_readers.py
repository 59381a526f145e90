"""A recording opens in an MCAP implementation other than the `mcap` package: pymcap-cli (small-mcap).

pymcap-cli is in the `test` extra (`pip install -e .[test]`); the tests skip only where it is absent.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from plcnet.trace import TraceReader

PYMCAP = shutil.which("pymcap-cli", path=f"{Path(sys.executable).parent}:{os.environ.get('PATH', '')}")
needs_pymcap = pytest.mark.skipif(PYMCAP is None, reason="pymcap-cli not installed (pip install -e .[test])")


def _pymcap(*args: str) -> subprocess.CompletedProcess[str]:
    assert PYMCAP is not None
    return subprocess.run(
        [PYMCAP, *args], capture_output=True, text=True, timeout=120, stdin=subprocess.DEVNULL
    )


@needs_pymcap
def test_pymcap_doctor_finds_no_error_or_warning(sample: Path) -> None:
    result = _pymcap("doctor", "--format", "jsonl", str(sample))
    records = [json.loads(line) for line in result.stdout.splitlines() if line.startswith("{")]
    summary = next(record for record in records if record["type"] == "summary")
    problems = [r for r in records if r["type"] == "finding" and r["severity"] in ("error", "warning")]
    assert problems == [] and result.returncode == 0, result.stdout + result.stderr
    assert (summary["errors"], summary["warnings"], summary["messages"]) == (0, 0, 56)


@needs_pymcap
def test_pymcap_cat_decodes_the_same_messages(sample: Path) -> None:
    result = _pymcap("cat", str(sample))
    assert result.returncode == 0, result.stderr
    theirs = sorted(
        (record["log_time"], record["topic"], json.dumps(record["message"], sort_keys=True))
        for record in map(json.loads, result.stdout.splitlines())
    )
    ours = sorted(
        (message.log_time_ns, message.topic, json.dumps(message.data, sort_keys=True))
        for message in TraceReader(sample).messages()
    )
    assert len(ours) == 56 and theirs == ours

"""Fixtures of the trace tests: a sample recording with every topic."""

from __future__ import annotations

from pathlib import Path

import pytest
from trace_samples import write_sample


@pytest.fixture
def sample(tmp_path: Path) -> Path:
    path = tmp_path / "sample.mcap"
    write_sample(path)
    return path

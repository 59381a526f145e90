"""A global transition's rounds timed from the recording: last Report (or Sync) to each firing."""

from __future__ import annotations

import pytest

from plcnet.trace.coordination import round_latencies

MS = 1_000_000


def test_each_participant_is_timed_from_the_last_announcement_before_its_firing() -> None:
    announcements = [(0, 2), (3 * MS, 2), (4 * MS, 7), (20 * MS, 2)]  # G2: two Reports, then a later round
    firings = [(5 * MS, "R", "G2"), (6 * MS, "MC", "G2"), (9 * MS, "CV1", "G7"), (21 * MS, "R", "G2")]
    result = round_latencies(announcements, firings)
    assert set(result) == {"G2", "G7"}
    g2 = result["G2"]
    assert g2.firings == 3
    assert g2.max_s == pytest.approx(0.003)  # MC, 3 ms after the round's last Report
    assert g2.p50_s == pytest.approx(0.002)
    assert g2.by_node_max_s == {"MC": pytest.approx(0.003), "R": pytest.approx(0.002)}
    assert result["G7"].max_s == pytest.approx(0.005)


def test_a_firing_without_an_announcement_before_it_is_left_out() -> None:
    result = round_latencies([(10 * MS, 1)], [(5 * MS, "R", "G1"), (12 * MS, "R", "G1")])
    assert result["G1"].firings == 1 and result["G1"].max_s == pytest.approx(0.002)
    assert round_latencies([], [(5 * MS, "R", "G1")]) == {}

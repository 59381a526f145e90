"""`plcnet trace`: the summary (text and JSON), the firing table, exports, and bad or cut files."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import can
import pytest
from trace_samples import TABLE2, cut_inside_data, sample_frames

from plcnet.cli import main


def _run(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    code = main(["trace", *argv])
    out, err = capsys.readouterr()
    return code, out, err


def test_json_summary_counts_what_was_recorded(sample: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, str(sample), "--json")
    assert (code, err) == (0, "")
    s = json.loads(out)
    frames = sample_frames()
    assert s["messages"] == 56 and s["frames"] == 31 and s["error_frames"] == 0
    assert s["duration_s"] == pytest.approx(0.305, abs=1e-6)
    expected_ids = Counter(
        f"0x{f.arbitration_id:08X}" if f.is_extended_id else f"0x{f.arbitration_id:03X}" for f in frames
    )
    assert s["frames_by_id"] == dict(expected_ids)
    assert s["frames_by_node"] == {"system": 10, "R": 10, "MC": 10, "(unknown)": 1}
    # 21 eight-byte and 6 two-byte 11-bit frames, 3 eight-byte 29-bit frames, one remote frame.
    bits = 21 * 135 + 6 * 75 + 3 * 160 + 55
    assert s["bus_bits"] == bits
    for rate in (125_000, 250_000, 500_000, 1_000_000):
        assert s["bus_load"][str(rate)] == pytest.approx(bits / (0.305 * rate), rel=1e-5)
    assert s["rejected"] == 3 and s["rejected_by_reason"] == {"bad_checksum": 2, "unknown_id": 1}
    assert s["firings"] == {
        "R": {"r_load": 2},
        "system": {"t1": 2, "t2": 2, "t3": 1, "t4": 1, "t5": 1, "t6": 1},
    }
    assert s["global_firings"] == {"G1": 2}
    assert s["global_rounds"] == {"total": 2, "coordinator": 2, "direct": 0}
    assert s["global_via"] == {"G1": "coordinator"}  # the system controller takes part
    assert s["workpieces"] == {"wp1": "S41", "2": "S11"}
    assert s["routes"]["wp1"] == {
        "workpiece": "wp1", "first_s": pytest.approx(0.1), "position": "S41", "left_s": None, "steps": [],
    }
    assert [(f["time_s"], f["node"], f["text"]) for f in s["faults"]] == [
        (pytest.approx(0.21), "MC", "vice did not clamp")
    ]
    assert [(h["node"], h["text"]) for h in s["holds"]] == [(None, "cell on hold: MC fault")]
    assert s["scan"]["R"]["scans"] == 30 and s["scan"]["R"]["overruns"] == 2
    assert s["scan"]["R"]["lateness_p99_s"] == 8e-4
    assert s["truncated"] is None


def test_text_summary_names_every_section(sample: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, str(sample))
    assert code == 0
    assert out.splitlines()[0] == f"{sample}: 0.305 s, 56 messages"
    for line in (
        "frames: 31",
        "    0x101              9",
        "    (unknown)          1",
        "rejected frames: 3 (bad_checksum 2, unknown_id 1)",
        "global firings 2 (coordinator 2, direct 0)",
        "  G1 2",
        "workpieces: 2",
        "  #wp1 in 0.10  at S41",
        "  #2 in 0.25  at S11",
        "faults: 1",
        "holds: 1",
        "  R             0.200    0.800    3.000   2 of 30",
    ):
        assert line in out.splitlines(), line
    load_500 = next(line for line in out.splitlines() if line.strip().startswith("500 kbit/s"))
    assert f"{100 * 3820 / (0.305 * 500_000):6.1f} %" in load_500


def test_firing_table_is_the_papers_table_2(sample: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, str(sample), "--firings")
    assert code == 0
    lines = out.splitlines()
    assert lines[0] == "controller system: 8 firings"
    rows = [line.split() for line in lines[2:]]
    assert [row[2] for row in rows] == [f"t{t}" for t, _ in TABLE2]
    assert [row[-1] for row in rows] == [",".join(f"p{p}" for p in marking) for _, marking in TABLE2]
    assert rows[1][3] == "[G1]"
    assert [float(row[1]) for row in rows] == pytest.approx([0.02 * (k + 1) for k in range(8)])


def test_firing_table_of_one_controller_as_json(sample: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, str(sample), "--firings", "--controller", "R", "--json")
    assert code == 0
    table = json.loads(out)
    assert list(table) == ["R"]
    assert [(row["fired"], row["global"], row["marking"]) for row in table["R"]] == [
        ("r_load", "G1", ["r2"])
    ] * 2


def test_unknown_controller_is_bad_input(sample: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, str(sample), "--firings", "--controller", "CV9")
    assert code == 2 and out == ""
    assert err == f"plcnet trace: {sample}: no firings of controller 'CV9' (controllers: system, R)\n"


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".log"])
def test_export_reads_back_equal(
    sample: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], suffix: str
) -> None:
    out_path = tmp_path / f"export{suffix}"
    code, out, _ = _run(capsys, str(sample), "--export", str(out_path))
    assert (code, out) == (0, f"{out_path}: 31 frames\n")
    options = {"relative_timestamp": False} if suffix == ".asc" else {}
    back = list(can.LogReader(out_path, **options))
    recorded = sample_frames()
    assert len(back) == len(recorded)
    first = recorded[0].timestamp
    for original, copy in zip(recorded, back, strict=True):
        # Frame content and direction exactly; ASC and BLF number channels instead of naming them.
        assert copy.equals(original, timestamp_delta=None, check_channel=suffix == ".log"), (original, copy)
        # ASC keeps microseconds relative to a start time it stores to the millisecond.
        if suffix == ".asc":
            assert copy.timestamp - back[0].timestamp == pytest.approx(original.timestamp - first, abs=1e-6)
            assert copy.timestamp == pytest.approx(original.timestamp, abs=1e-3)
        else:
            assert copy.timestamp == pytest.approx(original.timestamp, abs=1e-6)


def test_export_to_unknown_suffix_is_bad_input(
    sample: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    code, _, err = _run(capsys, str(sample), "--export", str(tmp_path / "x.unknown"))
    assert code == 2 and "x.unknown" in err and len(err.splitlines()) == 1


@pytest.mark.parametrize("name", ["x.mcap", "x.MCAP.gz"])
def test_export_to_mcap_is_bad_input(
    sample: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    code, out, err = _run(capsys, str(sample), "--export", str(tmp_path / name))
    assert (code, out) == (2, "") and name in err and len(err.splitlines()) == 1
    assert not (tmp_path / name).exists()


def test_truncated_file_still_summarised_with_a_warning(
    sample: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from plcnet.trace import Recorder

    path = tmp_path / "long.mcap"
    with Recorder(path, chunk_size=1024) as recorder:
        for i in range(2000):
            recorder.record_frame(
                can.Message(
                    timestamp=100 + i * 1e-3, arbitration_id=0x101, is_extended_id=False, data=bytes(8)
                ),
                node="R",
            )
    cut = tmp_path / "cut.mcap"
    size = cut_inside_data(path, cut)
    code, out, err = _run(capsys, str(cut), "--json")
    assert code == 1
    s = json.loads(out)
    assert 0 < s["frames"] < 2000 and s["frames_by_node"] == {"R": s["frames"]}
    assert err.startswith(
        f"plcnet trace: warning: {cut}: cut at byte {size} after {s['messages']} "
        "messages (last complete chunk ends at t="
    )
    assert len(err.splitlines()) == 1 and s["truncated"] in err


def test_garbage_is_exit_2_with_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    garbage = tmp_path / "garbage.mcap"
    garbage.write_bytes(bytes(range(256)) * 4)
    code, out, err = _run(capsys, str(garbage))
    assert (code, out) == (2, "")
    assert err == f"plcnet trace: {garbage}: not an MCAP recording (bad magic bytes)\n"
    code, _, err = _run(capsys, str(tmp_path / "missing.mcap"))
    assert code == 2 and err.startswith(
        f"plcnet trace: {tmp_path / 'missing.mcap'}: cannot read the recording"
    )

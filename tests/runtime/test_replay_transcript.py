"""`plcnet replay BUS --verify --transcript NODE=FILE`: generated controllers' runs on vcan0,
verified with the Python controllers on the host.

Why: the SocketCAN runs happen in the guest (tests/socketcan/test_c_controllers_on_vcan.py), but
what makes the verification trustworthy is that it fails where the run was not the Python
controller's: an output the controller would not have made, a frame read that was not on the bus
(or one on the bus that was never read), clocks that do not fit one bus, a controller killed
before it stopped. tests/data/transcripts holds one such run (the quick copy of the paper's cell,
one workpiece, every controller generated C on vcan0, `plcnet emulate` recording the bus); each
test alters one thing of it.
"""

from __future__ import annotations

import gzip
from pathlib import Path

import pytest

from plcnet.cli import main
from plcnet.runtime.replay_transcript import read_transcript

DATA = Path(__file__).resolve().parents[1] / "data" / "transcripts"
NODES = ("system", "CV1", "R", "MC", "CV2")


@pytest.fixture
def run(tmp_path: Path) -> dict[str, Path]:
    """The recorded run's transcripts, unpacked beside a copy of its bus record."""
    files = {node: tmp_path / f"{node}.transcript" for node in NODES}
    for node, path in files.items():
        path.write_bytes(gzip.decompress((DATA / f"{node}.transcript.gz").read_bytes()))
    return files


def verify(transcripts: dict[str, Path], *extra: str) -> int:
    return main(["replay", str(DATA / "emulate.mcap"), "--verify", *extra,
                 *(f"--transcript={node}={path}" for node, path in transcripts.items())])


def lines_of(path: Path) -> list[str]:
    return path.read_text().splitlines(keepends=True)


def test_the_recorded_run_verifies_node_by_node_on_one_clock(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    assert verify(run) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(" (")[0] for line in out[:-1]] == list(NODES)
    r = out[2]
    assert "outputs identical (19 firings)" in r, r
    assert "39 frames sent and 516 read are the bus record's" in r, r
    assert out[-1].startswith("one clock: every transcript puts the bus record's start at CLOCK_MONOTONIC")


def test_an_output_the_python_controller_would_not_make_is_the_divergence(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    lines = lines_of(run["R"])
    index = next(i for i, line in enumerate(lines) if line.startswith("> fire "))
    lines[index] = lines[index].replace("> fire ", "> fire ", 1).rstrip("\n").rsplit(" ", 1)[0] + " -\n"
    run["R"].write_text("".join(lines))
    assert verify({"R": run["R"]}) == 1
    err = capsys.readouterr().err
    assert f"divergence: R {run['R']}: line {index + 1} (answering 'scan " in err, err
    assert "the Python controller says 'fire " in err and " -'" in err, err


def test_a_frame_sent_that_never_reached_the_bus_is_caught(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """The transcript and the Python controller agree, the bus does not: a heartbeat sent twice."""
    lines = lines_of(run["MC"])
    index = next(i for i, line in enumerate(lines) if line.startswith("> (") and " can0 704#" in line)
    lines.insert(index + 1, lines[index])
    run["MC"].write_text("".join(lines))
    assert verify({"MC": run["MC"]}) == 1
    err = capsys.readouterr().err
    assert f"divergence: MC {run['MC']}: line {index + 2}" in err, err


def test_a_frame_on_the_bus_the_controller_never_read_is_caught(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """A Status frame CV2 read, left out of its transcript with nothing else changed: the Python
    controller tolerates the counter's gap as the C one would, the bus record does not."""
    lines = lines_of(run["CV2"])
    middle = len(lines) // 2
    index = next(i for i in range(middle, len(lines)) if lines[i].startswith("< (")
                 and " can0 385#" in lines[i] and lines[i + 1].startswith("< "))
    gone = lines.pop(index)
    run["CV2"].write_text("".join(lines))
    assert verify({"CV2": run["CV2"]}) == 1
    err = capsys.readouterr().err
    assert "divergence: CV2" in err and "bus record" in err, (gone, err)


def test_a_frame_read_past_the_acceptance_filter_is_caught(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """CV1 does not read R's Status: one in its transcript, as a frame it read, is caught (the
    Python controller's filtered port would drop it, so its answers alone would not tell)."""
    lines = lines_of(run["CV1"])
    index = next(i for i, line in enumerate(lines) if line.startswith("< (") and " can0 382#" in line)
    lines.insert(index, lines[index].replace(" can0 382#", " can0 383#"))
    run["CV1"].write_text("".join(lines))
    assert verify({"CV1": run["CV1"]}) == 1
    err = capsys.readouterr().err
    assert f"line {index + 1}: it read 383#" in err and "acceptance filter does not pass" in err, err


def test_frames_the_kernel_dropped_are_named_where_the_reads_miss_them(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    """A Status frame R read taken out and noted as dropped by the kernel (what the SocketCAN main
    writes when SO_RXQ_OVFL counts a drop): still a divergence, said with the drop."""
    lines = lines_of(run["R"])
    middle = len(lines) // 2
    index = next(i for i in range(middle, len(lines)) if lines[i].startswith("< (")
                 and " can0 385#" in lines[i] and lines[i + 1].startswith("< "))
    lines[index] = "# dropped 1\n"
    run["R"].write_text("".join(lines))
    assert verify({"R": run["R"]}) == 1
    err = capsys.readouterr().err
    assert "the kernel dropped 1 frames it would have read" in err and f"line {index + 1})" in err, err


def test_a_transcript_on_another_clock_is_not_of_the_same_bus(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    header, *rest = lines_of(run["CV1"])
    words = header.split(" ")
    words[3] = f"monotonic={float(words[3].split('=')[1]) + 1.0:.9f}"
    run["CV1"].write_text(" ".join(words) + "".join(rest))
    assert verify(run) == 1
    err = capsys.readouterr().err
    assert f"divergence: CV1 {run['CV1']}: its frames put the bus record's start at" in err, err


def test_a_controller_killed_before_it_stopped_is_verified_up_to_its_last_line(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    text = run["R"].read_text()
    cut = text[: text.index("\n", len(text) // 2) + 10]  # half, and a piece of a line
    run["R"].write_text(cut)
    assert not read_transcript(str(run["R"]), "R").complete
    assert verify({"R": run["R"]}) == 1
    captured = capsys.readouterr()
    assert captured.out.startswith("R (") and "outputs identical" in captured.out, captured
    assert f"{run['R']}: no '# stopped' line: the controller did not stop cleanly" in captured.err


@pytest.mark.parametrize(("change", "message"), [
    (lambda lines: ["plcnet-transcript 2 R\n", *lines[1:]], "line 1: 'plcnet-transcript 2 R' is not"),
    (lambda lines: [lines[0].replace(" R ", " MC "), *lines[1:]], "names controller 'MC', not 'R'"),
    (lambda lines: [*lines[:5], "< scan soon\n", *lines[5:]], "line 6: 'soon' is not a time"),
    (lambda lines: [*lines[:5], "> (1.0) can0 303#00\n", *lines[5:]], "line 6: '(1.0) can0 303#00' is not"),
    (lambda lines: [*lines[:5], "whatever\n", *lines[5:]], "line 6: 'whatever' is neither"),
    (lambda lines: [lines[0], *lines[2:]], "line 2: 'advance "),
    (lambda lines: [], "empty transcript"),
])
def test_a_transcript_that_is_not_one_is_bad_input(
    run: dict[str, Path], capsys: pytest.CaptureFixture[str], change, message: str
) -> None:
    run["R"].write_text("".join(change(lines_of(run["R"]))))
    assert verify({"R": run["R"]}) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"plcnet replay: {run['R']}:") or str(run["R"]) in err, err
    assert message in err and "Traceback" not in err and len(err.splitlines()) == 1, err


def test_bad_arguments_are_one_line_errors(run: dict[str, Path], capsys: pytest.CaptureFixture[str]) -> None:
    assert verify({"robot": run["R"]}) == 2
    assert "--transcript robot: no controller 'robot'" in capsys.readouterr().err
    assert verify({"R": run["R"]}, "--external=R=true") == 2
    assert "--transcript needs --verify of one bus record" in capsys.readouterr().err
    assert main(["replay", str(DATA / "emulate.mcap"), "--transcript", "R"]) == 2
    assert "--transcript 'R': not NODE=FILE" in capsys.readouterr().err
    assert verify({"R": run["R"].with_name("missing")}) == 2
    assert "cannot read the transcript" in capsys.readouterr().err

"""How a shared bus's reads are matched with the monitor's record (`InputViews`, shared mode).

A node in its own process hears the bus through its own connection, which may be up a while before
the recording's monitor is: its first drain can hold frames the monitor never heard, more than a
counter's worth, and an idle device's Status repeats its bytes each time the alive counter comes
round. So a frame the monitor records may have the content of an old read that needs no match and
of a new one that does: the new one gets it. A read nothing on record can explain is still a
divergence.
"""

from __future__ import annotations

from pathlib import Path

from plcnet.cell import load_cell
from plcnet.fieldbus import Endpoint, cell_database
from plcnet.runtime.replay_base import Describer
from plcnet.runtime.replay_views import InputViews
from plcnet.trace.records import CanFrame, ControlInputs, RawFrame

CELL = Path(__file__).resolve().parents[2] / "cells" / "robot_cell.yaml"
DATABASE = cell_database(load_cell(CELL))
MS = 1_000_000


def statuses(count: int) -> list[RawFrame]:
    """R's device Status at rest, `count` times: the bytes repeat every 16 (the alive counter)."""
    endpoint = Endpoint(DATABASE, "R_DEV")
    return [RawFrame.from_message(endpoint.encode("R_Status", {}), 0) for _ in range(count)]


def at(frame: RawFrame, time_ns: int) -> RawFrame:
    return RawFrame.from_message(frame.to_message(), time_ns)


def views(received: bool = False) -> InputViews:
    status_id = DATABASE.get_message_by_name("R_Status").frame_id
    return InputViews({"R": lambda frame: frame.frame_id == status_id},
                      Describer(DATABASE), exact=False, carried_in=False, local_senders=["R"], monitored=True,
                      stamps=True, received_stamps=received)


def walk(records: list[CanFrame | ControlInputs], received: bool = False,
         truncated: bool = False) -> str | None:
    """The first divergence's time and what was found, or None: the whole walk, then its end (of
    a file cut by a kill when `truncated`)."""
    replay = views(received)
    for record in records:
        divergence = replay.step([record])
        if divergence is not None:
            return f"{divergence.time:.3f} {divergence.found}"
    divergence = replay.finish(truncated)
    return None if divergence is None else f"{divergence.time:.3f} {divergence.found}"


def drain(time_ns: int, frames: list[RawFrame]) -> ControlInputs:
    return ControlInputs(time_ns, "R", tuple(at(f, time_ns) for f in frames))


def heard(time_ns: int, frame: RawFrame) -> CanFrame:
    return CanFrame(at(frame, time_ns), "R_DEV", "rx")


def test_a_repeat_of_an_old_first_drain_frame_goes_to_the_read_that_needs_it() -> None:
    frames = statuses(20)
    # The first drain read 18 frames (counters 0-15, 0, 1) before the monitor listened; the monitor
    # hears the next one, whose bytes equal the 3rd's (counter 2), and the node reads it after.
    records = [drain(1000 * MS, frames[:18]), heard(1020 * MS, frames[18]), drain(1025 * MS, [frames[18]])]
    assert frames[18].data == frames[2].data
    assert walk(records) is None


def test_a_read_just_before_the_monitor_recorded_it_is_matched_before_an_old_one() -> None:
    frames = statuses(20)
    records = [drain(1000 * MS, frames[:18]), drain(1100 * MS, [frames[18]]), heard(1101 * MS, frames[18]),
               drain(1500 * MS, [])]
    assert walk(records) is None


def test_a_read_of_a_frame_nobody_sent_is_still_a_divergence() -> None:
    frames = statuses(40)
    records = [drain(1000 * MS, frames[:3]), heard(1010 * MS, frames[3]), drain(1015 * MS, [frames[3]]),
               drain(1050 * MS, [frames[30]]), drain(1600 * MS, [])]
    found = walk(records)
    assert found is not None and found.startswith("1.050 R_Status"), found


def test_a_frame_the_bus_received_before_a_first_drain_that_did_not_have_it_yet() -> None:
    """The monitor stamps a frame with when the bus received it; the node's connection may hand it
    over later than the monitor's (over a server): a first drain whose frames repeat that content
    from before the monitor listened must leave it to the drain that read it."""
    frames = statuses(35)
    assert frames[34].data == frames[18].data == frames[2].data  # counter 2, three times round
    records = [heard(990 * MS, frames[34]), drain(1000 * MS, frames[:34]), drain(1030 * MS, [frames[34]]),
               drain(1500 * MS, [])]
    assert walk(records) is None


def test_a_read_at_the_cut_of_a_killed_process_file_is_in_flight_not_gone() -> None:
    """A process killed just after a scan read a frame: the monitor's record of it, a little
    behind, was in what the file lost. Only in a cut file, and only within the monitor's lag."""
    frames = statuses(6)
    for truncated, read_at, verdict in ((True, 1090, None), (False, 1090, "R_Status"),
                                         (True, 800, "R_Status")):
        replay = views()
        records = [heard(500 * MS, frames[0]), drain(510 * MS, [frames[0]]), drain(read_at * MS, [frames[5]]),
                   heard(1100 * MS, frames[1]), drain(1100 * MS, [frames[1]])]
        divergence = next((d for d in map(replay.step, ([r] for r in records)) if d is not None), None)
        divergence = divergence or replay.finish(truncated)
        found = None if divergence is None else divergence.found.split()[0]
        assert found == verdict, (truncated, read_at, divergence)


def test_a_node_that_stalls_after_its_first_drain_reads_what_the_bus_received_after_it() -> None:
    """A process that starts slowly: its first drain holds a backlog from before the monitor
    listened, then it does not scan for 0.6 s. The monitor, stamping each frame with when the bus
    received it, has the frames after the first drain; their bytes repeat the backlog's (the alive
    counter came round), and they are the second drain's, not the first's. With the monitor's
    thread's stamps (older recordings) a frame may be on record after the scan that read it, so
    there the first drain keeps its claim on what it may have read."""
    frames = statuses(25)
    assert frames[18].data == frames[2].data
    records: list[CanFrame | ControlInputs] = [drain(1000 * MS, frames[:18])]
    records += [heard((1020 + 50 * k) * MS, frames[18 + k]) for k in range(7)]
    records += [drain(1600 * MS, frames[18:25]), drain(2700 * MS, [])]
    assert walk(records, received=True) is None
    found = walk(records, received=False)
    assert found is not None and found.startswith("1.600 R_Status"), found


def test_in_a_cut_file_reads_after_the_monitors_last_record_are_in_flight() -> None:
    """A process killed while its monitor's thread was behind: the monitor's records stop at 1.0 s,
    the node's own go on to 1.4 s. Reads after the monitor's last record are in flight (their
    records went with the cut); a read before it of a frame nobody recorded is still a divergence,
    and so is the same file's story when it was not cut."""
    frames = statuses(12)
    tail = [drain((1100 + 100 * k) * MS, [frames[6 + k]]) for k in range(4)]

    def verdict(records: list[CanFrame | ControlInputs], truncated: bool) -> str | None:
        found = walk(records, received=True, truncated=truncated)
        return None if found is None else found.split()[0]

    recorded = [heard((900 + 20 * k) * MS, frames[k]) for k in range(6)]  # the last at 1.000 s
    walk_ = [recorded[0], drain(905 * MS, [frames[0]]), *recorded[1:], drain(1001 * MS, frames[1:6]), *tail]
    assert verdict(walk_, truncated=True) is None
    assert verdict(walk_, truncated=False) == "1.100"
    unexplained = [*walk_[:2], drain(910 * MS, [frames[11]]), *walk_[2:]]
    assert verdict(unexplained, truncated=True) == "0.910"


def test_a_first_drains_backlog_is_matched_from_its_end() -> None:
    """A first drain of 32 frames, the monitor listening since its 21st: the bus had received two
    more before the drain's time that the drain had not reached (it read the clock a little after
    the port), and the next drain read them. Matched from the front, the backlog's first frames
    (the same bytes, the alive counter come round) would take those two."""
    frames = statuses(40)
    assert frames[0].data == frames[16].data == frames[32].data
    records: list[CanFrame | ControlInputs] = [heard((1000 + 50 * (i - 20)) * MS, frames[i])
                                               for i in range(20, 34)]
    records.append(drain(1660 * MS, frames[:32]))
    records += [heard((1700 + 50 * (i - 34)) * MS, frames[i]) for i in range(34, 40)]
    records += [drain(2300 * MS, frames[32:40]), drain(3400 * MS, [])]
    assert walk(records, received=True) is None
    found = walk(records, received=False)
    assert found is not None and found.startswith("2.300 R_Status"), found

"""The global-transition protocols, without a bus: never partial, never twice, never stale."""

from __future__ import annotations

from plcnet.control.plan import SYSTEM, GlobalSpec, Via
from plcnet.control.protocol import CoordinatorSide, ParticipantSide, next_seq
from plcnet.net.formats.yaml_net import load_yaml_net

ROBOT = load_yaml_net(
    """
name: robot
transitions:
  G2: "load,-idle"
  G3: "idle,-load"
  G4: "unload,-idle"
  G5: "idle,-unload"
marking: [idle]
""",
    "robot.yaml",
)
MC = load_yaml_net(
    """
name: mc
transitions:
  G2: "busy,-free"
  G5: "free,-busy"
marking: [free]
""",
    "mc.yaml",
)
SYS = load_yaml_net(
    """
name: sys
transitions:
  G2: "a,-b"
  G5: "b,-a"
marking: [b]
""",
    "sys.yaml",
)


def spec(gid: str, *who: str, via: Via = Via.COORDINATOR) -> GlobalSpec:
    return GlobalSpec(gid, int(gid[1:]), who, tuple((w, gid) for w in who), via)


SPECS = (spec("G2", SYSTEM, "R", "MC"), spec("G4", "R"), spec("G5", SYSTEM, "R", "MC"))


def test_sequence_numbers_wrap_without_zero():
    assert next_seq(0) == 1
    assert next_seq(254) == 255
    assert next_seq(255) == 1


def test_coordinator_fires_only_when_every_machine_reported():
    c = CoordinatorSide(SPECS, {"R": ROBOT, "MC": MC, SYSTEM: SYS})
    assert c.on_report("G2", "R", 1, True) == "ok"
    assert c.ready({"G2"}, set()) == []
    assert c.on_report("G2", "MC", 1, True) == "ok"
    assert c.ready({"G2"}, set()) == ["G2"]
    # The system's own part must be enabled too, and no participant may be down.
    assert c.ready(set(), set()) == []
    assert c.ready({"G2"}, {"MC"}) == []
    assert c.fired("G2") == 1
    assert c.ready({"G2"}, set()) == []


def test_coordinator_refires_for_a_participant_that_missed_the_fire():
    c = CoordinatorSide(SPECS, {"R": ROBOT, "MC": MC, SYSTEM: SYS})
    c.on_report("G2", "R", 1, True)
    c.on_report("G2", "MC", 1, True)
    c.fired("G2")
    # MC never saw Fire(G2, 1) and reports again for firing 1: send that Fire again.
    assert c.on_report("G2", "MC", 1, True) == "refire"
    # A report for a firing long past is stale and changes nothing.
    assert c.on_report("G2", "MC", 7, True) == "stale"
    assert c.reports["G2"] == {}


def test_a_withdrawn_report_stops_the_firing():
    c = CoordinatorSide(SPECS, {"R": ROBOT, "MC": MC, SYSTEM: SYS})
    c.on_report("G2", "R", 1, True)
    c.on_report("G2", "MC", 1, True)
    c.on_report("G2", "MC", 1, False)
    assert c.ready({"G2"}, set()) == []


def test_conflicting_parts_drop_each_others_reports_on_both_sides():
    """R's parts of G2 and G4 both take R's idle token: firing one voids R's report of the other."""
    c = CoordinatorSide(SPECS, {"R": ROBOT, "MC": MC, SYSTEM: SYS})
    r = ParticipantSide("R", ROBOT, SPECS, retry_s=1.0)
    announced = r.to_announce({"G2", "G4"}, now=0.0)
    assert announced == [("G2", 1), ("G4", 1)]
    assert r.reserved == {"G2", "G4"}
    for gid, seq in announced:
        c.on_report(gid, "R", seq, True)
    c.on_report("G2", "MC", 1, True)
    assert c.conflict("G2", "G4")
    assert not c.conflict("G2", "G5")
    c.fired("G2")
    assert "R" not in c.reports["G4"]
    assert r.on_fire("G2", 1) == "G2"
    assert r.pending == {}  # G4's report went with the token
    # A repeated or stale Fire never fires a part twice.
    assert r.on_fire("G2", 1) is None
    assert r.on_fire("G4", 1) is None


def test_a_coordinated_report_goes_once_and_again_only_on_a_resync():
    """No retry traffic: the coordinator finds a lost report by the heartbeat's count."""
    r = ParticipantSide("R", ROBOT, SPECS, retry_s=1.0)
    assert r.to_announce({"G2"}, now=0.0) == [("G2", 1)]
    assert r.to_announce({"G2"}, now=0.5) == []
    assert r.to_announce({"G2"}, now=10.0) == []
    assert r.pending_reports() == [("G2", 1)]
    assert r.on_release("G2", 1)
    assert r.reserved == set()
    assert r.pending_reports() == []


def test_a_direct_request_without_reply_is_repeated():
    direct = (spec("G9", "R", "MC", via=Via.DIRECT),)
    robot = load_yaml_net("transitions: {G9: 'b,-a'}\nmarking: [a]\n", "r.yaml")
    r = ParticipantSide("R", robot, direct, retry_s=1.0)
    assert r.to_announce({"G9"}, 0.0) == [("G9", 1)]
    assert r.to_announce({"G9"}, 0.5) == []
    assert r.to_announce({"G9"}, 1.0) == [("G9", 1)]
    assert r.pending_reports() == []  # a request is not a report


def test_direct_sync_request_reply_is_idempotent():
    direct = (spec("G9", "R", "MC", via=Via.DIRECT),)
    robot = load_yaml_net("transitions: {G9: 'b,-a'}\nmarking: [a]\n", "r.yaml")
    mc = load_yaml_net("transitions: {G9: 'y,-x'}\nmarking: [x]\n", "m.yaml")
    r = ParticipantSide("R", robot, direct, retry_s=1.0)
    m = ParticipantSide("MC", mc, direct, retry_s=1.0)
    assert r.role("G9") == "initiator" and m.role("G9") == "responder"
    assert m.to_announce({"G9"}, 0.0) == []  # the responder never asks
    ((gid, seq),) = r.to_announce({"G9"}, 0.0)
    assert m.on_request(gid, seq) is False
    assert m.responder_ready(set()) == []  # not enabled at MC yet: wait
    assert m.responder_ready({"G9"}) == [("G9", 1)]
    assert m.responded("G9") == "G9"
    # The reply got lost; R asks again for the same firing: MC answers again, fires nothing.
    assert m.on_request("G9", 1) is True
    assert m.responder_ready({"G9"}) == []
    assert r.on_fire("G9", 1) == "G9"
    assert r.on_fire("G9", 1) is None

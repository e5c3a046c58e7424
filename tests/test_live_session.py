"""The Qt-free pose session (faceapp.live.session) and its plain events, without Qt: a recording
link stands in for the window's TransportLink."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.hardware.head import Head, parse_head
from faceapp.live.events import Event
from faceapp.live.session import Session

HEAD = """
[head]
name = "pair"
[transport]
kind = "null"
[[actuators]]
name = "brow"
channel = 0
min = 0
max = 200
neutral = 50
learn = true
[[actuators]]
name = "brow_right"
channel = 1
min = 0
max = 200
neutral = 50
mirror = "brow"
[[actuators]]
name = "jaw"
channel = 2
min = 10
max = 110
neutral = 20
"""


class RecordingLink:
    """What the session asked of its link, in order."""

    def __init__(self):
        self.calls: list[tuple] = []

    @property
    def sent(self) -> list[list[float]]:
        return [c[1] for c in self.calls if c[0] == "send"]

    def send(self, pose: np.ndarray) -> None:
        self.calls.append(("send", np.asarray(pose).tolist()))

    def open(self, head: Head, kind: str, port: str | None = None, baudrate: int | None = None) -> None:
        self.calls.append(("open", head.name, kind, port, baudrate))

    def close_transport(self) -> None:
        self.calls.append(("close",))

    def shutdown(self) -> None:
        self.calls.append(("shutdown",))


class Listener:
    """Every event of a session, in order."""

    def __init__(self, session: Session):
        self.seen: list[tuple] = []
        session.head_changed.connect(lambda head: self.seen.append(("head", head.name)))
        session.values_changed.connect(lambda values: self.seen.append(("values", values.tolist())))
        session.message.connect(lambda level, text: self.seen.append(("message", level, text)))
        session.stop_requested.connect(lambda: self.seen.append(("stop",)))


@pytest.fixture
def head() -> Head:
    return parse_head(HEAD)


@pytest.fixture
def session(head) -> Session:
    return Session(head, RecordingLink())


def test_set_values_clamps_links_mirrors_sends_and_announces(session):
    seen = Listener(session).seen
    out = session.set_values([500, 0, 0])
    assert out.tolist() == [200, 200, 10]                  # clamped, the follower follows its leader
    assert session.values.tolist() == [200, 200, 10]
    assert session.link.sent == [[200, 200, 10]]
    assert seen == [("values", [200, 200, 10])]


def test_a_mapping_changes_only_the_actuators_it_names(session):
    session.set_values({"jaw": 60})
    assert session.values.tolist() == [50, 50, 60]
    session.set_values({"brow": 70})
    assert session.values.tolist() == [70, 70, 60]


def test_an_unchanged_pose_is_sent_again_but_not_announced(session):
    seen = Listener(session).seen
    session.set_values([50, 50, 20])                      # = neutral, what the session starts at
    assert session.link.sent == [[50, 50, 20]] and seen == []


def test_dragging_the_follower_moves_the_leader(session):
    session.set_value("brow_right", 120)
    assert session.values.tolist() == [120, 120, 20]


def test_the_announced_values_are_a_copy(session):
    got = []
    session.values_changed.connect(got.append)
    session.set_value("jaw", 30)
    got[0][:] = 0
    assert session.values.tolist() == [50, 50, 30]


def test_randomize_moves_only_learned_leaders_within_range(session):
    session.set_value("jaw", 99)
    values = session.randomize(np.random.default_rng(3))
    assert 0 <= values[0] <= 200 and values[0] == round(values[0])
    assert values[1] == values[0]                         # the follower follows, not drawn itself
    assert values[2] == 99                                # not learned: kept
    again = Session(session.head, RecordingLink())
    again.set_value("jaw", 99)
    assert again.randomize(np.random.default_rng(3)).tolist() == values.tolist()


def test_escape_stops_jobs_first_then_sends_neutral_and_says_so(session):
    session.set_value("jaw", 90)
    seen = Listener(session).seen
    session.escape()
    assert seen[0] == ("stop",)
    assert seen[1] == ("values", [50, 50, 20])
    assert seen[2][:2] == ("message", "info")
    assert session.link.sent[-1] == [50, 50, 20]


def test_set_head_closes_the_old_link_then_goes_to_the_new_neutral(session, head):
    other = parse_head(HEAD.replace('name = "pair"', 'name = "other"').replace("neutral = 20", "neutral = 80"))
    session.set_value("jaw", 90)
    session.link.calls.clear()
    seen = Listener(session).seen
    session.set_head(other)
    assert session.link.calls == [("close",)]               # nothing is sent to a head being replaced
    assert session.head is other and session.values.tolist() == [50, 50, 80]
    assert seen == [("head", "other"), ("values", [50, 50, 80])]


def test_connection_requests_go_to_the_link_with_the_current_head(session):
    session.connect_head("frame", "loop://", 57600)
    session.resend()
    session.disconnect_head()
    session.shutdown()
    assert session.link.calls == [("open", "pair", "frame", "loop://", 57600), ("send", [50, 50, 20]),
                                  ("close",), ("shutdown",)]


def test_note_reaches_every_listener(session):
    first, second = [], []
    session.message.connect(lambda *a: first.append(a))
    session.message.connect(lambda *a: second.append(a))
    session.note("warning", "careful")
    assert first == second == [("warning", "careful")]


def test_event_order_disconnect_and_changes_during_emit():
    event = Event()
    calls = []

    def once(x):
        calls.append(("once", x))
        event.disconnect(once)                              # a callback may disconnect itself

    event.connect(once)
    event.connect(lambda x: calls.append(("always", x)))
    event.emit(1)
    event.emit(2)
    assert calls == [("once", 1), ("always", 1), ("always", 2)]
    event.disconnect(once)                                  # not connected any more: ignored
    assert len(event) == 1


def test_an_error_in_a_listener_reaches_the_caller_after_the_pose_went_out(session):
    def broken(_values):
        raise RuntimeError("listener broke")

    session.values_changed.connect(broken)
    with pytest.raises(RuntimeError, match="listener broke"):
        session.set_value("jaw", 40)
    assert session.link.sent == [[50, 50, 40]]              # the head got the pose all the same

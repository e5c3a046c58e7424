"""The Mirror page with a blendshape sender (issue 20, item 4): the source chooser offers the network
senders with a port field and one line of help, a blendshape source's bars take the picture's place,
and the sender's packets are counted on the page.

The page is driven by a real Live Link Face sender on loopback (packets built by the source's own
``build_packet``, sent from a UDP socket as the phone would), into a model with an AU route
(:func:`au_route_fixtures.tiny_au_mirror_model`) on the simulated head, on the real clock.
"""
from __future__ import annotations

import socket
import time

import numpy as np
import pytest

pytest.importorskip("PySide6")
pytest.importorskip("pytestqt")

from au_route_fixtures import ROM_CSV, read_blendshape_csv, tiny_au_mirror_model  # noqa: E402
from faceapp.data.observation import BLENDSHAPE_NAMES, Observation  # noqa: E402
from faceapp.gui.blendshape_view import FIRST, SHOWN, BlendshapeBars  # noqa: E402
from faceapp.gui.mirror_page import MirrorPage  # noqa: E402
from faceapp.gui.mirror_run import check_source  # noqa: E402
from faceapp.learn.modelfile import save_model  # noqa: E402
from faceapp.util.errors import UserError  # noqa: E402
from faceapp_cameras.livelink_udp import UDP_NAMES, build_packet  # noqa: E402
from sources_fixtures import Sender  # noqa: E402
from mirror_pages import open_page  # noqa: E402
from sources_fixtures import free_port  # noqa: E402

TIMEOUT_MS = 20000
"""Longest wait for the page to show one thing (the machine may be loaded); never reached when it works."""


@pytest.fixture(scope="module")
def au_model(tmp_path_factory):
    est, meta = tiny_au_mirror_model(24, seed=5)
    return save_model(tmp_path_factory.mktemp("gui_blend") / "au.faceapp", est, meta)


def make_page(qtbot, model=None, source: str = "sim-person") -> MirrorPage:
    return open_page(qtbot, model, source, (1280, 720), calibrate_frames=3)


def face_packet(frame: int, **shapes: float) -> bytes:
    """A Live Link Face packet with ``shapes`` (ARKit names) set and every other value 0."""
    values = [0.0] * len(UDP_NAMES)
    for name, v in shapes.items():
        values[UDP_NAMES.index(name)] = v
    return build_packet(values, frame=frame)


def observation(**shapes: float) -> Observation:
    b = np.zeros(len(BLENDSHAPE_NAMES))
    for name, v in shapes.items():
        b[BLENDSHAPE_NAMES.index(name)] = v
    return Observation(success=True, confidence=1.0, blendshapes=b)


# -- the source chooser ------------------------------------------------------------------------------
def test_chooser_offers_the_network_senders_with_a_port_field(qtbot):
    page = make_page(qtbot)
    form, fields = page.form, page.form.source_fields
    offered = [form.source.itemText(i) for i in range(form.source.count())]
    assert {"livelink:11111", "vmc:39539", "ifacialmocap", "facsvatar"} <= {s.split(":")[0] for s in offered} | \
        set(offered)
    assert not form.session_form.isRowVisible(fields.field)          # sim-person needs no port
    assert "simulated person" in fields.help.text()
    form.set_source("livelink:11111")
    assert form.session_form.isRowVisible(fields.field)
    assert fields.label.text() == "Port" and fields.field.text() == "11111"
    assert "Live Link Face" in fields.help.text() and "this port" in fields.help.toolTip()
    for spec in offered:                       # each help is one line in the page's column
        form.set_source(spec)
        qtbot.wait(1)
        line = fields.help.fontMetrics().lineSpacing()
        assert fields.help.heightForWidth(fields.help.width()) < 2 * line, (spec, fields.help.text())
    form.set_source("livelink:11111")
    fields.field.textEdited.emit("12000")                           # the operator types a port
    assert form.source.currentText() == "livelink:12000"
    form.set_source("ifacialmocap")
    assert fields.label.text() == "Phone address" and "iFacialMocap" in fields.help.text()
    form.set_source("0")
    assert not form.session_form.isRowVisible(fields.field) and "webcam 0" in fields.help.text()


@pytest.mark.parametrize("spec, words", [("livelink:11l11", "'11l11' is not a port number"),
                                         ("vmc:70000", "'70000' is not a port number"),
                                         ("livelink:80", "port 80 needs administrator rights"),
                                         ("facsvatar:tcp://127.0.0.1:x", "'x' is not a port number")])
def test_a_bad_port_is_told_in_plain_words(qtbot, au_model, spec, words):
    with pytest.raises(UserError, match=words):
        check_source(spec)
    page = make_page(qtbot, au_model, spec)
    assert page.start() is None and not page.running
    assert words in page.error_label.text() and "1024 to 65535" in page.error_label.text()


def test_a_port_in_use_is_told_in_plain_words(qtbot, au_model):
    taken = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    taken.bind(("127.0.0.1", 0))
    try:
        port = taken.getsockname()[1]
        page = make_page(qtbot, au_model, f"livelink:127.0.0.1:{port}")
        assert page.start() is not None
        qtbot.waitUntil(lambda: not page.running, timeout=TIMEOUT_MS)
        assert f"UDP port {port} is already in use" in page.error_label.text()
        assert not page.human.showing_blendshapes and not page.packets.isVisible()
    finally:
        taken.close()


def test_good_specs_pass_the_port_check():
    for spec in ("livelink", "livelink:11111", "livelink:127.0.0.1:11111", "vmc:39539", "ifacialmocap:10.0.0.7",
                 "facsvatar", "facsvatar:tcp://127.0.0.1:5571", "0", "video.mp4", "sim-person"):
        check_source(spec)


# -- the bars --------------------------------------------------------------------------------------
def test_bars_keep_their_rows_and_items(qtbot):
    view = BlendshapeBars()
    qtbot.addWidget(view)
    assert len(view.shown) == SHOWN and set(view.shown) <= set(FIRST)    # nothing moved yet
    items = len(view.getPlotItem().items)
    view.show_observation(Observation.failed())                      # nothing came yet: no "no face"
    assert view.note.toPlainText() == "waiting for the sender's first face"
    view.show_observation(observation(JawOpen=0.7, TongueOut=0.4))
    assert view.bar("JawOpen") == pytest.approx(0.7)
    assert view.bar("TongueOut") == pytest.approx(0.4)                # an active shape took a row
    assert view.shown.index("JawOpen") < view.shown.index("TongueOut")   # rows in region order
    rows = list(view.shown)
    view.show_observation(observation(JawOpen=0.2, EyeLookUpLeft=0.02))  # below the hysteresis: rows stay
    assert view.shown == rows and view.bar("EyeLookUpLeft") is None
    assert view.bar("JawOpen") == pytest.approx(0.2)
    view.show_observation(Observation.failed())
    assert view.note.toPlainText() == "no face"
    assert view.bar("JawOpen") == pytest.approx(0.2)                  # the last values, greyed
    view.show_observation(observation(JawOpen=0.5))
    assert view.note.toPlainText() == "" and view.bar("JawOpen") == pytest.approx(0.5)
    assert len(view.getPlotItem().items) == items and view.updates == 5


# -- the page with a real sender -------------------------------------------------------------------
def test_page_shows_a_live_link_senders_blendshapes_and_packets(qtbot, au_model):
    port = free_port()
    page = make_page(qtbot, au_model, f"livelink:127.0.0.1:{port}")
    assert page.start() is not None, page.error
    qtbot.waitUntil(lambda: page.live.session is not None and page.human.showing_blendshapes, timeout=TIMEOUT_MS)
    assert not page.human_view.isVisible() and page.human.blendshapes.isVisible()   # no picture to show
    assert page.packets.isVisible()
    qtbot.waitUntil(lambda: "nothing received yet" in page.packets.state.text(), timeout=TIMEOUT_MS)
    sender = Sender(("127.0.0.1", port))
    bars = page.human.blendshapes
    try:
        frame = 0

        def shows(name: str, value: float) -> bool:
            nonlocal frame
            frame += 1
            sender.send(face_packet(frame, JawOpen=0.7, MouthSmileLeft=0.25))
            time.sleep(0.01)
            v = bars.bar(name)
            return v is not None and abs(v - value) < 1e-6

        qtbot.waitUntil(lambda: shows("JawOpen", 0.7), timeout=TIMEOUT_MS)
        assert bars.bar("MouthSmileLeft") == pytest.approx(0.25)
        qtbot.waitUntil(lambda: shows("JawOpen", 0.7) and "AU route from the blendshapes" in page.status.text(),
                        timeout=TIMEOUT_MS)                  # not the geometric alignment the route does not use
        # the value is written beside the bar too (at the numbers' rate, a few times a second)
        qtbot.waitUntil(lambda: shows("JawOpen", 0.7) and bars.texts[bars.shown.index("JawOpen")].toPlainText()
                        == "0.70", timeout=TIMEOUT_MS)
        qtbot.waitUntil(lambda: page.packets.state.text().find("receiving") >= 0, timeout=TIMEOUT_MS)
        received = int(page.packets.counts["received"].text().replace(",", ""))
        assert received >= 1 and page.packets.counts["malformed"].text() == "0"

        sender.send(b"\x07not a live link packet")            # a wrong version: malformed
        sender.send(face_packet(frame + 1, JawOpen=0.7)[:-3])  # cut short: malformed
        qtbot.waitUntil(lambda: page.packets.counts["malformed"].text() == "2", timeout=TIMEOUT_MS)
        assert page.live.snapshot().packets["malformed"] == 2

        sender.send(build_packet(None, frame=frame + 2))       # the phone lost the face
        qtbot.waitUntil(lambda: bars.note.toPlainText() == "no face", timeout=TIMEOUT_MS)
        # the sender stops: the page says so
        qtbot.waitUntil(lambda: "sender stopped" in page.packets.state.text(), timeout=TIMEOUT_MS)
    finally:
        sender.close()
    page.stop()
    qtbot.waitUntil(lambda: not page.running and page.summary is not None, timeout=TIMEOUT_MS)
    assert page.summary["packets"]["malformed"] == 2
    assert page.summary["packets"]["received"] == int(page.packets.counts["received"].text().replace(",", ""))


def test_a_live_link_face_csv_shows_bars_and_no_packet_counters(qtbot, au_model):
    if not ROM_CSV.exists():
        pytest.skip(f"{ROM_CSV} is not here")
    page = make_page(qtbot, au_model, str(ROM_CSV))
    assert "CSV" in page.form.source_fields.help.text()
    assert page.start() is not None, page.error
    bars = page.human.blendshapes
    qtbot.waitUntil(lambda: bars.updates >= 10 and page.live.snapshot().row.human.has_blendshapes,
                    timeout=TIMEOUT_MS)
    assert page.human.showing_blendshapes and not page.human_view.isVisible()
    assert not page.packets.isVisible() and page.live.snapshot().packets is None   # a file counts no packets
    page.stop()
    qtbot.waitUntil(lambda: not page.running, timeout=TIMEOUT_MS)
    row = page.live.snapshot().row      # the page drew the last row once more as the session ended
    # the bars show the file's values of the last frame drawn (the file's own numbers, by ARKit name)
    take = read_blendshape_csv(ROM_CSV, limit=row.frame + 1)[row.frame]
    for name in bars.shown:
        assert bars.bar(name) == pytest.approx(min(max(take[BLENDSHAPE_NAMES.index(name)], 0.0), 1.0), abs=1e-6)


def test_a_webcam_through_the_landmarker_shows_its_blendshape_bars(qtbot, au_model):
    """Camera frames through the landmarker extractor: the bars of what it reads, as for an iPhone."""
    page = open_page(qtbot, au_model, "sim-person", (1280, 720), extractor="landmarker")
    assert page.start() is not None, page.error
    qtbot.waitUntil(lambda: page.live.session is not None and page.human.showing_blendshapes, timeout=TIMEOUT_MS)
    bars = page.human.blendshapes
    qtbot.waitUntil(lambda: bars.updates > 5 and bars.note.toPlainText() == "", timeout=TIMEOUT_MS)
    assert 0.0 <= bars.bar(bars.shown[0]) <= 1.0
    assert not page.packets.isVisible()                  # a camera, not a sender: no packet counters
    page.stop()
    qtbot.waitUntil(lambda: not page.running, timeout=TIMEOUT_MS)

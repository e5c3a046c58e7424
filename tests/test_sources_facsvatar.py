"""The FACSvatar camera over loopback ZeroMQ: AUs rescaled to OpenFace's 0-5, pose, ARKit
blendshapes, end of stream and low-confidence frames without a face, malformed messages counted and
skipped; an endpoint nothing listens on and a missing pyzmq are clear errors."""
from __future__ import annotations

import socket
import sys

import numpy as np
import pytest

from faceapp.data.observation import AU_NAMES, BLENDSHAPE_NAMES
from faceapp.util.errors import UserError
from faceapp_cameras.facsvatar import FacsvatarSource, build_message, endpoint_of
from faceapp_cameras.netsource import wait_for
from sources_fixtures import free_port, read_face, read_frame, sent


def test_endpoints():
    assert endpoint_of("facsvatar") == "tcp://127.0.0.1:5571"
    assert endpoint_of("facsvatar:5572") == "tcp://127.0.0.1:5572"
    assert endpoint_of("facsvatar:tcp://10.0.0.2:5571") == "tcp://10.0.0.2:5571"
    with pytest.raises(UserError, match="not a ZeroMQ endpoint"):
        endpoint_of("facsvatar:somewhere")


def test_nothing_listening_is_a_clear_error():
    pytest.importorskip("zmq")
    port = free_port(socket.SOCK_STREAM)
    with pytest.raises(UserError, match=f"nothing answers at tcp://127.0.0.1:{port}"):
        FacsvatarSource(f"facsvatar:tcp://127.0.0.1:{port}")


def test_without_pyzmq(monkeypatch):
    monkeypatch.setitem(sys.modules, "zmq", None)
    with pytest.raises(UserError, match=r"needs pyzmq.*faceapp\[facsvatar\]"):
        FacsvatarSource("facsvatar")


def test_messages_over_zeromq():
    zmq = pytest.importorskip("zmq")
    ctx = zmq.Context()
    pub = ctx.socket(zmq.PUB)
    pub.setsockopt(zmq.LINGER, 0)
    port = pub.bind_to_random_port("tcp://127.0.0.1")
    src = FacsvatarSource(f"facsvatar:tcp://127.0.0.1:{port}")
    try:
        au = {name: (k + 1) / 32 for k, name in enumerate(AU_NAMES)}
        au["AU61"] = 0.5                                  # a gaze AU OpenFace does not estimate: ignored
        hello = build_message(au=au, pose={"pose_Rx": 0.125, "pose_Ry": -0.25, "pose_Rz": 0.5})
        # a SUB socket joins a little after it connects: send until the first message gets through
        assert wait_for(lambda: pub.send_multipart(hello) or src.counters()["received"] > 0, 5.0)
        obs = read_face(src)
        np.testing.assert_allclose(obs.aus, [(k + 1) / 32 * 5 for k in range(len(AU_NAMES))])
        assert obs.has_aus and obs.pose_r.tolist() == [0.125, -0.25, 0.5]
        assert not obs.has_blendshapes
        base = src.counters()["received"]
        pub.send_multipart(build_message(blendshapes={"jawOpen": 0.75, "eyeBlinkLeft": 0.5, "Expr_x": 1.0}))
        obs = read_face(src)
        for _ in range(50):                 # copies of the hello sent while the SUB socket joined
            if obs.has_blendshapes:
                break
            obs = read_face(src)
        assert obs.blendshapes[BLENDSHAPE_NAMES.index("JawOpen")] == 0.75
        assert obs.blendshapes[BLENDSHAPE_NAMES.index("EyeBlinkLeft")] == 0.5
        assert "blendshapes" in src.groups
        bad = [[b"openface", b"1"], [b"openface", b"1", b"{not json"], [b"openface", b"1", b"[1, 2]"],
               build_message(au={"AU01": "high"}), build_message(blendshapes={"Expressions_mouthOpen_max": 1.0})]
        for b in bad:
            pub.send_multipart(b)
        pub.send_multipart([b"openface", b"", b""])        # the publisher's stream ended
        sent(src, base + 2 + len(bad))
        assert not read_frame(src).success
        pub.send_multipart([b"openface", b"2", b'{"frame": 3, "confidence": 0.2}'])   # low confidence
        assert not read_frame(src).success
        c = src.counters()
        assert c["malformed"] == len(bad) and c["no_face"] == 2
    finally:
        src.close()
        pub.close()
        ctx.term()
    assert not src._thread.is_alive()
    assert f"{len(bad)} malformed" in src.warnings[-1]

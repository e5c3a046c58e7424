"""A network face sender over loopback into a whole mirror session: how many of the faces sent
reach the loop, how often a frame without a face cuts into the stream, and how soon the loop
sees that the sender stopped.

    python benchmarks/mirror_network.py [--sender livelink|ifacialmocap|vmc|facsvatar]
        [--model M] [--seconds 2] [--rate 60] [--runs 5] [--also 5]

A sender streams ``--rate`` distinct faces a second for ``--seconds`` into the network source of
``--sender``, read by a mirror session (AU route, simulated head on the real clock, files in a
temporary folder, as ``faceapp mirror`` runs it).  Each sender's packets are built as that sender
writes them, every frame whole: Live Link Face's binary packet (61 values, its frame rate in the
header), iFacialMocap's v2 text (52 shapes in hundredths and the head), a VMC bundle (52
``/VMC/Ext/Blend/Val`` then ``Apply``, OSC over UDP), a FACSvatar message (the 17 AUs on its 0..1
scale and the pose, JSON over ZeroMQ PUB/SUB).  Which frame a face is travels in two shapes (AU01
and AU02 for FACSvatar) in hundredths, so iFacialMocap's resolution carries it too.

Per run it counts the loop's frames, the frames with a face, the distinct faces among them, the
*gaps*: frames without a face between the first and the last face, which the sender never sent
(each makes the loop hold and the GUI's bars blink), and *stop*: milliseconds from the last packet
sent to the loop's first frame without a face after it (how late "the sender stopped" comes).
The source says "nothing came" after :data:`faceapp_cameras.netsource.IDLE_PERIODS` frame
periods; the baseline, measured in the same run (alternating), is one period (what it was
before); ``--also`` adds other values to the alternation.  Prints the medians of ``--runs`` runs
of each.  Without ``--model`` a small model is trained first (about 20 s).  Figures only, nothing
is asserted; on a loaded machine the gaps grow with the load.
"""
from __future__ import annotations

import argparse
import socket
import statistics
import tempfile
import threading
import time
from fractions import Fraction
from pathlib import Path
from typing import Any, Callable

SENDERS = ("livelink", "ifacialmocap", "vmc", "facsvatar")
BASE = 100
"""A frame's number travels as two values in hundredths: ``i % BASE`` and ``i // BASE + 1``."""


def train_model(root: Path) -> Path:
    from faceapp.cli import main
    ds, model = root / "ds", root / "m.faceapp"
    assert main(["record", "--head", "simulated", "--random-frames", "32", "--neutral-ratio", "0.25",
                 "--hold-frames", "1", "--interp-steps", "0", "--interp-frames", "none", "--out", str(ds),
                 "--quiet"]) == 0
    assert main(["train", str(ds), "--out", str(model)]) == 0
    return model


def free_udp_port() -> int:
    """A loopback UDP port nobody listens on now (iFacialMocap listens and asks on the same port)."""
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def face_values(i: int) -> dict[str, float]:
    """Frame ``i``'s shapes by ARKit name: its number in the two blinks, the jaw half open."""
    return {"EyeBlinkLeft": (i % BASE) / 100, "EyeBlinkRight": (i // BASE + 1) / 100, "JawOpen": 0.5}


def ifacialmocap_name(name: str) -> str:
    """iFacialMocap's spelling of an ARKit name: ``eyeBlink_L``, but ``jawLeft``, ``mouthRight``
    (a direction, not a side), as on its developer page."""
    low = name[0].lower() + name[1:]
    if name in ("JawLeft", "JawRight", "MouthLeft", "MouthRight"):
        return low
    for side, short in (("Left", "_L"), ("Right", "_R")):
        if low.endswith(side):
            return low[: -len(side)] + short
    return low


class Stream:
    """One sender's side: the camera spec the mirror opens, then ``send(i)`` of frame ``i``."""

    def __init__(self, sender: str, rate: float):
        self.sender, self.rate = sender, rate
        self.sock: Any = None
        self._ctx: Any = None
        self.to: tuple[str, int] | None = None
        if sender == "facsvatar":
            import zmq
            self._ctx = zmq.Context()
            self.sock = self._ctx.socket(zmq.PUB)
            self.sock.setsockopt(zmq.LINGER, 0)
            port = self.sock.bind_to_random_port("tcp://127.0.0.1")
            self.spec = f"facsvatar:tcp://127.0.0.1:{port}"
        elif sender == "ifacialmocap":
            self.spec = f"ifacialmocap:127.0.0.1:{free_udp_port()}"   # asks itself: the request is skipped
        else:
            self.spec = f"{sender}:127.0.0.1:0"
        self._build: Callable[[int], Any] = getattr(self, f"_{sender}")

    def connect(self, source: Any) -> None:
        """Aim at the opened source; for ZeroMQ wait until the SUB socket has joined, sending
        "stream ended" messages (frames without a face, before the first face) at the stream's
        rate, so the rate the source measures from them is the sender's."""
        if self.sender == "facsvatar":
            end = time.monotonic() + 5.0
            while source.counters()["received"] == 0:
                assert time.monotonic() < end, "the SUB socket never joined"
                self.sock.send_multipart([b"openface", b"", b""])
                time.sleep(1 / self.rate)
            return
        self.to = source.address
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))

    def send(self, i: int) -> None:
        packet = self._build(i)
        if self.sender == "facsvatar":
            self.sock.send_multipart(packet)
        else:
            self.sock.sendto(packet, self.to)

    def close(self) -> None:
        if self.sock is not None:
            self.sock.close()
        if self._ctx is not None:
            self._ctx.term()

    # -- the packets, one builder per sender ---------------------------------------------------
    def _livelink(self, i: int) -> bytes:
        import numpy as np

        from faceapp_cameras.livelink_udp import UDP_NAMES, build_packet
        v = np.zeros(len(UDP_NAMES))
        for name, value in face_values(i).items():
            v[UDP_NAMES.index(name)] = value
        fr = Fraction(self.rate).limit_denominator(1000)
        return build_packet(v, frame=i, rate=(fr.numerator, fr.denominator))

    def _ifacialmocap(self, i: int) -> bytes:
        from faceapp.data.observation import BLENDSHAPE_NAMES
        from faceapp_cameras.ifacialmocap import build_text
        values = dict.fromkeys(BLENDSHAPE_NAMES, 0.0) | face_values(i)
        return build_text({ifacialmocap_name(n): v for n, v in values.items()},
                          head=(-2.5, 1.25, 0.5, 0.01, -0.02, -0.3), version=2).encode("utf-8")

    def _vmc(self, i: int) -> bytes:
        from pythonosc.osc_bundle_builder import IMMEDIATELY, OscBundleBuilder
        from pythonosc.osc_message_builder import OscMessageBuilder

        from faceapp.data.observation import BLENDSHAPE_NAMES
        from faceapp_cameras.vmc import APPLY, VAL
        values = dict.fromkeys(BLENDSHAPE_NAMES, 0.0) | face_values(i)
        bundle = OscBundleBuilder(IMMEDIATELY)
        for name, value in values.items():              # "perfect sync": ARKit names, lower camel
            msg = OscMessageBuilder(VAL)
            msg.add_arg(name[0].lower() + name[1:])
            msg.add_arg(float(value))
            bundle.add_content(msg.build())
        bundle.add_content(OscMessageBuilder(APPLY).build())
        return bundle.build().dgram

    def _facsvatar(self, i: int) -> list[bytes]:
        from faceapp.data.observation import AU_NAMES
        from faceapp_cameras.facsvatar import build_message
        au = dict.fromkeys(AU_NAMES, 0.0)
        au["AU01"], au["AU02"], au["AU26"] = (i % BASE) / 100, (i // BASE + 1) / 100, 0.5
        return build_message(au=au, pose={"pose_Rx": 0.05, "pose_Ry": -0.02, "pose_Rz": 0.01},
                             stamp=int(time.time() * 1e6), frame=i)

    def mark(self, obs: Any) -> tuple[int, int]:
        """Which frame a face the loop read is (the two values :func:`face_values` gave it)."""
        if self.sender == "facsvatar":
            a, b = obs.aus[0] / 5, obs.aus[1] / 5           # OpenFace's 0..5 back to FACSvatar's 0..1
        else:
            from faceapp.data.observation import BLENDSHAPE_NAMES
            a = obs.blendshapes[BLENDSHAPE_NAMES.index("EyeBlinkLeft")]
            b = obs.blendshapes[BLENDSHAPE_NAMES.index("EyeBlinkRight")]
        return round(float(a) * 100), round(float(b) * 100)


def one_run(model: Path, out: Path, seconds: float, rate: float, sender: str) -> dict[str, float]:
    from faceapp.live.mirror_job import open_session, run_session
    from faceapp.live.mirror_settings import MirrorSettings

    stream = Stream(sender, rate)
    stop = threading.Event()
    session = open_session(model, stream.spec, MirrorSettings.from_values({"route": "au"}),
                           head_name="simulated", out=out, stop=stop)
    source = session.loop.feed.source
    seen: list[tuple[bool, Any, float]] = []     # (face, which frame, when the loop gave the row)
    result: dict = {}
    runner = threading.Thread(target=lambda: result.update(s=run_session(session, lambda row: seen.append(
        (row.success, stream.mark(row.human) if row.success else None, time.monotonic())))))
    runner.start()
    try:
        while not seen:
            time.sleep(0.005)
        stream.connect(source)
        n = int(seconds * rate)
        t0 = time.monotonic()
        for i in range(n):
            stream.send(i)
            last_sent = time.monotonic()
            time.sleep(max(0.0, t0 + (i + 1) / rate - time.monotonic()))
        time.sleep(0.3)
    finally:
        stop.set()
        runner.join()
        stream.close()
    faces = [k for k, (ok, _, _) in enumerate(seen) if ok]
    gaps = sum(1 for ok, _, _ in seen[faces[0]:faces[-1] + 1] if not ok) if faces else 0
    after = [t for ok, _, t in seen[faces[-1] + 1:] if not ok] if faces else []
    stop_ms = (after[0] - last_sent) * 1000 if after else float("nan")
    return {"sent": n, "frames": len(seen), "faces": len(faces),
            "distinct": len({m for ok, m, _ in seen if ok}), "gaps": gaps, "stop_ms": stop_ms}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sender", choices=SENDERS, default="livelink")
    ap.add_argument("--model", type=Path, default=None)
    ap.add_argument("--seconds", type=float, default=2.0)
    ap.add_argument("--rate", type=float, default=60.0)
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--also", type=float, action="append", default=[],
                    help="another IDLE_PERIODS value to alternate with (repeatable)")
    args = ap.parse_args()
    if not 1 <= args.rate * args.seconds < BASE * 99:
        ap.error(f"--rate x --seconds must give 1..{BASE * 99 - 1} frames")

    from faceapp_cameras import netsource

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        model = args.model or train_model(root)
        settings = {"1 period (baseline)": 1.0, f"{netsource.IDLE_PERIODS:g} periods (now)": netsource.IDLE_PERIODS}
        settings.update({f"{p:g} periods": p for p in args.also})
        results: dict[str, list[dict[str, float]]] = {k: [] for k in settings}
        for r in range(args.runs):
            for name, periods in settings.items():       # alternating, so all see the same load
                netsource.IDLE_PERIODS = periods
                results[name].append(one_run(model, root / f"out-{r}-{periods:g}", args.seconds, args.rate,
                                             args.sender))
        print(f"{args.sender} at {args.rate:g}/s for {args.seconds:g} s into a mirror session; "
              f"medians of {args.runs} runs")
        print(f"{'idle after':24} {'sent':>6} {'frames':>7} {'faces':>6} {'distinct':>9} {'gaps':>6} "
              f"{'stop ms':>8} {'gaps per run':>14}")
        for name, runs in results.items():
            med = {k: statistics.median(x[k] for x in runs) for k in runs[0]}
            each = ",".join(f"{x['gaps']:.0f}" for x in runs)
            print(f"{name:24} {med['sent']:6.0f} {med['frames']:7.0f} {med['faces']:6.0f} "
                  f"{med['distinct']:9.0f} {med['gaps']:6.0f} {med['stop_ms']:8.1f} {each:>14}")


if __name__ == "__main__":
    main()

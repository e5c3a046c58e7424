"""Helpers shared by several test modules (no tests here)."""
from __future__ import annotations

import contextlib
import os
import subprocess
import sys
import tempfile
import textwrap
import time
from pathlib import Path

import cv2
import numpy as np

from faceapp.data.dataset import FRAMES_DIR, SAMPLES_FILE, format_sample_row, frame_name, samples_header, write_meta
from faceapp.data.observation import Observation
from faceapp.hardware.camera import Frame, FrameSource
from faceapp.plugins import registries

BAND = 16  # pixels per actuator band of a PoseCamera frame
BLANK_ROWS = (3, 9)  # rows of make_dataset whose frames are blank (no face)


class PoseCamera(FrameSource):
    """Films the transport: actuator i is a grey band of value last_sent[i].  ``stale`` frames sit
    in a driver-like buffer (a read returns the frame taken ``stale`` reads ago) until ``flush``."""

    kind = "pose"

    def __init__(self, transport, stale: int = 0, honour_flush: bool = True, truth: bool = False,
                 fail_at: int | None = None):
        self.transport = transport
        self.clock = transport.clock
        self.fps = 30.0
        self.stale = stale
        self.honour_flush = honour_flush
        self.truth = truth
        self.fail_at = fail_at
        self.buffer: list[tuple[np.ndarray, np.ndarray]] = []
        self.reads = 0

    def _shoot(self) -> tuple[np.ndarray, np.ndarray]:
        v = self.transport.last_sent
        v = self.transport.head.neutral if v is None else v
        img = np.zeros((48, len(v) * BAND, 3), np.uint8)
        img[:] = np.repeat(v.astype(np.uint8), BAND)[None, :, None]
        return img, v.copy()

    def read(self) -> Frame | None:
        if self.fail_at is not None and self.reads == self.fail_at:
            raise RuntimeError("camera crashed")
        self.clock.sleep(1.0 / self.fps)
        self.buffer.append(self._shoot())
        img, v = self.buffer.pop(0) if len(self.buffer) > self.stale else self.buffer[0]
        self.reads += 1
        truth = None
        if self.truth:  # landmarks that encode the filmed pose, so features/sim.csv can be checked
            lm = np.zeros((68, 2))
            lm[: len(v), 0] = v
            truth = Observation(success=True, confidence=1.0, landmarks_2d=lm, landmarks_3d=np.zeros((68, 3)),
                                pose_t=np.zeros(3), pose_r=np.zeros(3), aus=np.zeros(17))
        return Frame(img, self.clock.now(), self.reads - 1, truth=truth)

    def flush(self) -> None:
        if self.honour_flush:
            self.buffer.clear()


def make_dataset(folder: Path, rows: int = 12, blank: tuple[int, ...] = BLANK_ROWS, quality: int = 95) -> Path:
    """A small dataset folder in the documented layout: sim frames in holds of three (neutral,
    random, neutral, ...), one pose per hold; the ``blank`` rows show no face; JPEG ``quality``."""
    reg = registries()
    head = reg.heads.get("simulated")
    transport = reg.transports.get("sim").open(head)
    cam = reg.frame_sources.get("sim").open("sim", head=head, transport=transport)
    (folder / FRAMES_DIR).mkdir(parents=True)
    rng = np.random.default_rng(3)
    lines = [",".join(samples_header(head.names)) + "\n"]
    for r in range(rows):
        step, kind = r // 3, ("neutral" if (r // 3) % 2 == 0 else "random")
        if r % 3 == 0:  # one pose per hold of three frames
            values = head.neutral.astype(float).copy()
            if kind == "random":
                for a in head.learned:
                    values[head.index(a.name)] = float(rng.integers(0, 256))
            transport.send_now(values)
            transport.clock.sleep(head.settle)
            cam.flush()
        img = cam.read().image
        if r in blank:
            img = np.full_like(img, 40)
        name = frame_name(r, "jpg")
        cv2.imwrite(str(folder / FRAMES_DIR / name), img, [cv2.IMWRITE_JPEG_QUALITY, quality])
        lines.append(format_sample_row(step, kind, r % 3, r / 30, values, name))
    (folder / SAMPLES_FILE).write_text("".join(lines))
    write_meta(folder, {"format": 1, "status": "complete", "head": head.to_dict(), "protocol": {}, "seed": 0})
    cam.close()
    transport.close()
    return folder


def make_distribution(root: Path, dist: str, module: str, body: str) -> None:
    """A real installed distribution (dist-info with a `faceapp` entry point) on a sys.path folder."""
    (root / module).mkdir(parents=True)
    (root / module / "__init__.py").write_text(textwrap.dedent(body))
    info = root / f"{dist}-1.0.dist-info"
    info.mkdir()
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {dist}\nVersion: 1.0\n")
    (info / "entry_points.txt").write_text(f"[faceapp]\n{module} = {module}\n")


TINY_RECORDING = {"random_frames": 2, "hold_frames": 1, "interp_steps": 1}
"""A 12-frame protocol for the Record wizard's tests: 2 random poses, 1 frame per hold, 1 step."""


def make_record_wizard(qtbot):
    """The Record wizard on the simulated head, shown offscreen."""
    from faceapp.gui.record_page import RecordWizard

    reg = registries()
    w = RecordWizard(reg.heads.get("simulated"), reg)
    qtbot.addWidget(w)
    w.resize(1100, 800)
    w.show()
    return w


def settled_truth(head, pose):
    """The simulated head's ground truth two seconds after ``pose`` was commanded."""
    from faceapp.util.clock import VirtualClock
    from faceapp_head_sim.world import SimWorld

    world = SimWorld(head, clock=VirtualClock(), seed=0)
    world.command(pose)
    world.clock.sleep(2.0)
    return world.truth()


def tiny_mirror_model(poses: int, seed: int):
    """A distances + ridge model of the simulated head, trained on the ground truth of ``poses``
    settled random poses (landmarks with 0.5 mm of extractor-like noise): ``(estimator, meta)``
    for :func:`faceapp.learn.modelfile.save_model`, fast enough for any test."""
    from faceapp.features import kinds
    from faceapp.hardware.rig import resolve_head
    from faceapp.learn.neutral import eye_centre_distance
    from faceapp.learn.training import fit_model

    head = resolve_head("simulated")
    rng = np.random.default_rng(seed)
    learned = [head.index(n) for n in head.learned_names]
    X, Y = [], []
    for _ in range(poses):
        pose = head.neutral.copy()
        pose[learned] = rng.uniform(0, 255, len(learned))
        truth = settled_truth(head, pose)
        truth.landmarks_3d = truth.landmarks_3d + rng.normal(0, 0.5, truth.landmarks_3d.shape)
        X.append(kinds.build("distances", truth)[0])
        Y.append(pose[learned])
    X, Y = np.array(X), np.array(Y)
    neutral = settled_truth(head, head.neutral)
    front = kinds.frontal_landmarks(neutral.landmarks_3d, neutral.pose_r)[0]
    meta = {"head_name": head.name, "head": head.to_dict(), "actuators": head.learned_names,
            "feature_kind": "distances", "transfers": True, "extractor": "sim", "model": "ridge",
            "feature_names": kinds.feature_names("distances"), "n_features": X.shape[1],
            "feature_ranges": {"min": X.min(axis=0).tolist(), "max": X.max(axis=0).tolist()},
            "neutral": {"landmarks": front.tolist(), "aus": neutral.aus.tolist(), "pose_r": neutral.pose_r.tolist(),
                        "iod": eye_centre_distance(front), "frames": 1}}
    return fit_model("ridge", X, Y).estimator, meta


@contextlib.contextmanager
def tmpfs(path: Path, options: str, old_files: dict[str, str] | None = None, read_only: bool = False):
    """A real small (or read-only) file system at ``path`` for disk-error tests: a tmpfs mounted with
    ``options`` (e.g. ``size=256k``), holding ``old_files`` (relative path -> text) written before it
    is remounted read-only when ``read_only``; unmounted afterwards.  Skips without mount rights."""
    import pytest

    path.mkdir(exist_ok=True)
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", options, "tmpfs", str(path)], capture_output=True)
    if r.returncode:
        pytest.skip(f"cannot mount a tmpfs here ({r.stderr.decode().strip()})")
    try:
        for name, text in (old_files or {}).items():
            (path / name).parent.mkdir(parents=True, exist_ok=True)
            (path / name).write_text(text)
        if read_only:
            subprocess.run(["mount", "-o", "remount,ro", str(path)], check=True)
        yield path
    finally:
        subprocess.run(["umount", str(path)], capture_output=True)


ALAB_FRAME = 18          # ff ff 01 <14 values> <sum8>


def alab_frames(data: bytes) -> np.ndarray:
    """The A-Lab head's frames on the wire (``ff ff 01``, 14 value bytes, sum8), one row each."""
    assert len(data) % ALAB_FRAME == 0, len(data)
    frames = [data[i:i + ALAB_FRAME] for i in range(0, len(data), ALAB_FRAME)]
    for f in frames:
        assert f[:3] == b"\xff\xff\x01" and f[17] == sum(f[2:17]) & 0xFF
    return np.array([list(f[3:17]) for f in frames], dtype=float)


def jaw_lips_head(name: str, safety: str) -> str:
    """A two-actuator head file (``jaw`` 0..255 at neutral 0, ``lips`` 0..255 at neutral 50) on a
    byte frame ``7e <jaw> <lips>`` at 50 Hz, with ``safety`` as its ``[safety]`` table's body."""
    return f"""
[head]
name = "{name}"
[transport]
kind = "frame"
rate_hz = 50
[transport.frame]
start = [0x7E]
checksum = "none"
[safety]
{safety.strip()}
[[actuators]]
name = "jaw"
channel = 0
min = 0
max = 255
neutral = 0
[[actuators]]
name = "lips"
channel = 1
min = 0
max = 255
neutral = 50
"""


STALL_NAMES = ("eyebrow_up", "mouth_corner_up", "jaw_down")
SIM_ACTUATOR = """
[[actuators]]
name = "{name}"
channel = {channel}
min = 0
max = 255
neutral = 0
learn = true
"""


def sim_stall_head(path: Path, transport: str = 'stall = "jaw_down@40"') -> Path:
    """A head file at ``path``: three learned actuators (:data:`STALL_NAMES`) on the simulated
    head, ``transport`` added to its ``[transport]`` table (by default the jaw stalls at 40)."""
    path.write_text(f"""
[head]
name = "stalltest"
label = "three simulated actuators"
settle = 0.25
camera = "sim"

[transport]
kind = "sim"
rate_hz = 50
{transport}

[safety]
max_speed = 600
""" + "".join(SIM_ACTUATOR.format(name=n, channel=i) for i, n in enumerate(STALL_NAMES)))
    return path


def two_dynamixels(*, port: str = "", rate_hz: int = 1000, max_speed: int = 1_000_000, dynamixel: str = "") -> str:
    """A head file of two Dynamixel servos: ``a`` (ID 1, raw 0..300) and ``b`` (ID 2, raw 340..0,
    reversed), each 0..100; ``dynamixel`` is added before the position table."""
    port_line = f'port = "{port}"\n' if port else ""
    return f"""
[head]
name = "two"
[transport]
kind = "dynamixel"
{port_line}baudrate = 57600
timeout = 0.2
rate_hz = {rate_hz}
{dynamixel}
[transport.dynamixel.position]
a = [0, 300]
b = [340, 0]                 # reversed
[safety]
max_speed = {max_speed}
watchdog_s = 0
[[actuators]]
name = "a"
channel = 1
min = 0
max = 100
neutral = 0
[[actuators]]
name = "b"
channel = 2
min = 0
max = 100
neutral = 100
"""


_REFERENCE_TICKER = (
    "import sys, time\n"
    "with open(sys.argv[1], 'w', buffering=1) as f:\n"
    "    while True:\n"
    "        f.write(f'{time.perf_counter()}\\n')\n"
    "        time.sleep(0.01)\n")
STALL_S = 0.03
"""A gap of the reference ticker's 10 ms sleep beyond this was the machine stalling it."""


class LoopGaps:
    """The GUI thread's event-loop gaps (between ticks of a 10 ms timer) while a job runs, and the
    machine's own stalls taken out of them.

    Why not the bare gaps: on a stalled machine (CI's shared cores, or ours under load) nothing is
    scheduled for a second or more, and a bound on the bare gaps fails without the GUI having done
    anything wrong.  A second *process* ticks the same way (its own interpreter, so neither the GIL
    nor a blocked GUI thread can hold it up) and writes its ticks to a file; a stretch where it did
    not tick either was the machine, not the GUI.  What is left of a gap, :meth:`blocked`, is the
    time the GUI thread could have run and did not: a job holding the GIL, or a wait in the GUI
    thread, still shows in full.  ``perf_counter`` is the system's monotonic clock, the same in both
    processes."""

    def __init__(self) -> None:
        fd, name = tempfile.mkstemp(prefix="faceapp-ticks-", suffix=".txt")
        os.close(fd)
        self.path = Path(name)
        self.ticks: list[float] = []

    def __enter__(self) -> "LoopGaps":
        from PySide6.QtCore import QTimer   # here: core tests import this module without Qt

        self._ref = subprocess.Popen([sys.executable, "-c", _REFERENCE_TICKER, str(self.path)])
        deadline = time.perf_counter() + 30.0
        while not (self.path.exists() and self.path.read_text().count("\n") >= 2):
            assert time.perf_counter() < deadline, "the reference ticker did not start"
            time.sleep(0.01)
        self._timer = QTimer()
        self._timer.setInterval(10)
        self._timer.timeout.connect(lambda: self.ticks.append(time.perf_counter()))
        self._timer.start()
        self.ticks.append(time.perf_counter())     # the job's start and end bound the first and last gap
        return self

    def __exit__(self, *exc) -> None:
        self._timer.stop()
        self.ticks.append(time.perf_counter())
        time.sleep(0.03)                       # the reference's tick after the GUI's last one
        self._ref.terminate()
        self._ref.wait(10)
        lines = self.path.read_text().splitlines()
        self.path.unlink()
        self.reference = [float(v) for v in lines[:-1] if v.strip()]   # the last line may be cut

    def gaps(self) -> list[float]:
        """The bare gaps (s) between the GUI thread's ticks."""
        return [b - a for a, b in zip(self.ticks, self.ticks[1:])]

    def stalls(self) -> list[tuple[float, float]]:
        """The stretches (start, end) when the reference process did not tick (:data:`STALL_S`)."""
        return [(a, b) for a, b in zip(self.reference, self.reference[1:]) if b - a > STALL_S]

    def blocked(self) -> list[float]:
        """Each gap less the time within it when the reference process did not tick either
        (:meth:`stalls`)."""
        stalls = self.stalls()
        out = []
        for a, b in zip(self.ticks, self.ticks[1:]):
            stalled = sum(max(0.0, min(b, s1) - max(a, s0)) for s0, s1 in stalls)
            out.append(b - a - stalled)
        return out

    def report(self) -> str:
        g, blk = self.gaps(), self.blocked()
        return (f"{len(g)} gaps, max {max(g) * 1000:.0f} ms, of it the GUI's {max(blk) * 1000:.0f} ms "
                f"(reference stalls {len(self.stalls())})")

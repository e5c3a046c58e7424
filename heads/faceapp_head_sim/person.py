"""The ``sim-person`` camera: a second simulated person whose true actuator values are known.

It measures mirror mode (issue 13): the person plays random poses of the learned actuators (and
some neck motion) on a face of its own, and every frame carries the values that made it
(``frame.meta["truth_values"]``, the person's actuator positions) besides its ground-truth
observation (``frame.truth``).  Spec ``sim-person[:OPTION=VALUE,...]``:

``identity=I``  ``0`` (default) is the robot's own face.  ``1`` and more are other face geometries
                (see :func:`identity_params`): face proportions changed by 8-14 % (eye spacing,
                nose-to-chin, mouth width), another size and place in the frame, a head-pose offset
                of about 10 degrees, and expression amplitudes 1.3 times the robot's.
``seed=S``      the poses and the physics noise (default 0).
``neutral=T``   seconds of neutral face at the start, for the mirror's calibration (default 3).
``hold=T``      mean seconds a pose is held (default 1.0; each hold is 0.6-1.4 times it).
``neutral_ratio=R``  share of poses that are the neutral face (default 0.2).
``neck=A``      neck motion, as a share of each neck actuator's half range (default 0.25).
``yaw=DEG``     head turning (issue 20): the head sweeps smoothly within +-DEG degrees of yaw
                (0..60, default 0) while the expression changes, from the first frame on (so the
                mirror's calibration sees a turned face too); ``pitch=DEG`` the same for nodding
                (0..45).  Each sweep is a sine whose period (3-5 s for yaw, 4-7 s for pitch) and
                phase come from the seed; it comes on top of the neck motion and the identity's
                pose offset.  The turn is a rigid rotation seen through the pinhole camera
                (:class:`HeadTurn`): the truth's 3D landmarks are turned rigidly about a pivot
                :data:`TURN_PIVOT_MM` behind the face and the 2D truth is their projection, so a
                truly pose-free feature is the same at every angle; the picture is warped to match
                (the photo's depth map, blended into the still background).  ``frame.truth.pose_r``
                is the pose rendered; ``frame.meta["sweep_deg"]`` is the sweep's (yaw, pitch).
                Beyond about 35 degrees the picture breaks up (the far cheek folds over a photo
                warp); the truth stays exact.
``away=T0-T1``  the face leaves the picture between T0 and T1 seconds (no face there: the
                mirror's face-lost behaviour); repeatable as ``away=1-2;5-6``.
``frames=N``    the source ends after N frames (default: never).
``fps``, ``noise``  as for the ``sim`` camera (fps 1..240).
``render=0``    no pixels, only the truth (a tiny blank image): for tests with the ``sim`` extractor.

Each option is a :class:`~faceapp.util.params.Param` of :data:`PERSON_PARAMS` with its range, and
``hold`` is at least one frame: a value outside is refused naming the option (``fps=0.0000001`` would
make one read a wait of four months, ``hold=1e-9`` a billion poses a frame).

Time: like the ``sim`` camera, a read on a virtual clock advances the clock by one frame period,
and on a real clock it waits for the next frame slot.  The person's world runs on the loop's clock
(``transport.clock``), apart from the robot's world.
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import cv2
import numpy as np

from faceapp.data.observation import Observation
from faceapp.features.facemodel import euler_to_matrix, matrix_to_euler
from faceapp.hardware.camera import Frame, FrameSource, FrameSourceKind
from faceapp.hardware.head import Head
from faceapp.hardware.transport import Transport
from faceapp.util.clock import VirtualClock
from faceapp.util.errors import UserError
from faceapp.util.params import Param, by_name

from .cadence import next_due
from .camera import FPS
from .deform import shared_deformer
from .params import CAMERA, CH, CHANNELS
from .render import Renderer, geometry_only
from .world import SimWorld

PREFIX = "sim-person"
PERSON_PARAMS: tuple[Param, ...] = (
    Param("identity", int, 0, vmin=0, vmax=1_000_000, help="0: the robot's own face; 1 and more: other faces"),
    Param("seed", int, 0, vmin=0, vmax=2**32 - 1, help="seed of the poses and the physics noise"),
    Param("neutral", float, 3.0, vmin=0, vmax=3600, unit="s", help="neutral face at the start"),
    Param("hold", float, 1.0, vmin=0, vmax=3600, unit="s", help="mean time a pose is held (at least one frame)"),
    Param("neutral_ratio", float, 0.2, vmin=0, vmax=1, label="neutral_ratio", help="share of poses that are the neutral face"),
    Param("neck", float, 0.25, vmin=0, vmax=1, help="neck motion, share of each neck actuator's half range"),
    Param("yaw", float, 0.0, vmin=0, vmax=60, unit="deg", help="head turning: the head sweeps within +-this yaw"),
    Param("pitch", float, 0.0, vmin=0, vmax=45, unit="deg", help="head nodding: the head sweeps within +-this pitch"),
    Param("away", str, "", help="START-END[;START-END...] seconds without a face"),
    Param("frames", int, 0, vmin=0, default_text="never", help="the source ends after this many frames"),
    FPS,
    Param("noise", float, CAMERA.noise, vmin=0, vmax=100, help="sensor noise SD in grey levels"),
    Param("render", int, 1, choices=(0, 1), help="0: no pixels, only the truth"),
)
OPTIONS = by_name(PERSON_PARAMS)
NECK_CHANNELS = ("yaw", "pitch", "roll")
EXPRESSION = np.array([c not in NECK_CHANNELS + ("gaze_x", "gaze_y") for c in CHANNELS])


@dataclass(frozen=True)
class Identity:
    """How a person's face differs from the robot's (identity 0 changes nothing)."""

    eye_spacing: float = 1.0     # horizontal scale around the eyes
    mouth_width: float = 1.0     # horizontal scale around the mouth
    nose_chin: float = 1.0       # vertical scale below the nose
    scale: float = 1.0           # overall size in the frame
    shift: tuple[float, float] = (0.0, 0.0)   # pixels
    pose_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)   # yaw, pitch, roll offset
    amplitude: float = 1.0       # expression channels x this

    @property
    def changes_geometry(self) -> bool:
        return (self.eye_spacing, self.mouth_width, self.nose_chin, self.scale, self.shift) != (1, 1, 1, 1, (0, 0))


def identity_params(identity: int) -> Identity:
    """Identity 1 is fixed (documented numbers); 2 and more draw the same kinds of change at random."""
    if identity == 0:
        return Identity()
    if identity == 1:
        return Identity(eye_spacing=1.10, mouth_width=0.91, nose_chin=1.12, scale=0.88, shift=(38.0, 14.0),
                        pose_deg=(8.0, -5.0, 3.0), amplitude=1.3)
    rng = np.random.default_rng([identity, 0x1D])

    def change() -> float:
        return float(1.0 + rng.choice([-1, 1]) * rng.uniform(0.08, 0.14))

    yaw, pitch, roll = rng.normal(0, 1, 3)
    direction = np.array([yaw, pitch, roll]) / np.linalg.norm([yaw, pitch, roll])
    return Identity(eye_spacing=change(), mouth_width=change(), nose_chin=change(), scale=float(rng.uniform(0.8, 1.1)),
                    shift=(float(rng.uniform(-50, 50)), float(rng.uniform(-25, 25))),
                    pose_deg=tuple(float(v) for v in 10.0 * direction), amplitude=float(rng.uniform(1.2, 1.4)))


@dataclass(frozen=True)
class HeadSweep:
    """The person turning the head: yaw and pitch (degrees) as sines of their own period and phase,
    drawn from the seed, so the sweep is smooth, deterministic and stays within +-``yaw``/``pitch``."""

    yaw: float = 0.0
    pitch: float = 0.0
    seed: int = 0

    @property
    def moves(self) -> bool:
        return self.yaw > 0 or self.pitch > 0

    @cached_property
    def _shape(self) -> tuple[float, float, float, float]:
        rng = np.random.default_rng([self.seed, 0x4EAD])
        return (float(rng.uniform(3.0, 5.0)), float(rng.uniform(4.0, 7.0)),
                float(rng.uniform(0, 2 * np.pi)), float(rng.uniform(0, 2 * np.pi)))

    def at(self, t: float) -> tuple[float, float]:
        """(yaw, pitch) in degrees at ``t`` seconds from the start."""
        if not self.moves:
            return 0.0, 0.0
        ty, tp, py, pp = self._shape
        return (self.yaw * math.sin(2 * math.pi * t / ty + py), self.pitch * math.sin(2 * math.pi * t / tp + pp))


TURN_PIVOT_MM = 90.0
"""The sweep turns the head about a point this far behind the landmarks' centroid (along the face's
own depth axis): about where a real head turns, in front of the neck."""
TURN_ITERATIONS = 5
TURN_STEP_PX = 8.0


class HeadTurn:
    """The sweep's turn of the whole head: a rigid rotation seen through the pinhole camera.

    Truth: the 3D landmarks (camera coordinates, mm) are rotated by ``R = euler(pitch, -yaw, 0)``
    (OpenFace's convention, as :func:`faceapp.features.facemodel.euler_to_matrix`) about a pivot
    :data:`TURN_PIVOT_MM` behind their centroid, the pose becomes ``R @ R_before`` and the 2D
    landmarks are the projection of the turned points: exactly a turned rigid face.  Picture: each
    pixel of the head is put at its depth (the photo's depth map, as :func:`~.render._truth` puts
    the landmarks), turned and projected the same way, blended into the still background by the
    head weight (:class:`~.deform.Deformer`); the backward map is found on the deformer's coarse
    grid by Newton steps (:data:`TURN_ITERATIONS`) from the exact inverse of a flat face, and
    upsampled for ``cv2.remap``.  Picture and truth agree to 1-3 px on average at 30 degrees (0.7-1.7
    at 15 degrees of pitch); the nose tip is off by 10-50 px where the turned nose hides the cheek
    behind it, which a warp of one photo cannot show.  Beyond about 35 degrees the far cheek folds
    over and the picture breaks up (the truth stays exact)."""

    def __init__(self, deformer: Any, warp: "FaceWarp | None" = None):
        self.d = deformer
        self.warp = warp
        self.f = CAMERA.focal_px
        self.c = np.array([CAMERA.width / 2.0, CAMERA.height / 2.0])
        self.z0 = CAMERA.focal_px * CAMERA.mm_per_px
        self.s = CAMERA.mm_per_px
        self._map: np.ndarray | None = None

    def _photo(self, pts: np.ndarray) -> np.ndarray:
        """Where output points of the frame (expression, neck and identity applied) lie in the photo,
        for its depth and head weight: back through the identity's warp, then the renderer's map."""
        if self.warp is not None:
            x, y = self.warp.inverse(pts[..., 0], pts[..., 1])
            pts = np.stack([x, y], -1)
        return pts if self._map is None else self.d.sample(self._map, pts)

    def _turned(self, pts: np.ndarray, depth_mm: np.ndarray, rot: np.ndarray, pivot: np.ndarray) -> np.ndarray:
        z = self.z0 - depth_mm
        xyz = np.concatenate([(pts - self.c) * (z / self.f)[..., None], z[..., None]], -1)
        moved = (xyz - pivot) @ rot.T + pivot
        return self.c + self.f * moved[..., :2] / moved[..., 2:3]

    def apply(self, image: np.ndarray | None, truth: Observation, yaw: float, pitch: float,
              ch: np.ndarray | None = None) -> tuple[np.ndarray | None, Observation]:
        """The frame (``image``, or ``None`` for the truth alone) and its truth turned by ``yaw`` and
        ``pitch`` degrees; ``ch`` are the channel values it was rendered with (where each of its
        pixels comes from in the photo, for the depth)."""

        if not truth.success:
            return image, truth
        rot = euler_to_matrix(np.radians([pitch, -yaw, 0.0]))
        before = euler_to_matrix(np.asarray(truth.pose_r, dtype=float))
        lm2 = np.asarray(truth.landmarks_2d, dtype=float)
        l3 = np.asarray(truth.landmarks_3d, dtype=float)
        pivot = l3.mean(axis=0) + before @ np.array([0.0, 0.0, TURN_PIVOT_MM])
        l3n = (l3 - pivot) @ rot.T + pivot
        l2n = self.c + self.f * l3n[:, :2] / l3n[:, 2:3]
        x0, y0 = l2n.min(axis=0)
        x1, y1 = l2n.max(axis=0)
        new = dataclasses.replace(
            truth, landmarks_2d=l2n, landmarks_3d=l3n, pose_r=matrix_to_euler(rot @ before),
            pose_t=(np.asarray(truth.pose_t, dtype=float) - pivot) @ rot.T + pivot,
            face_box=(float(x0), float(y0), float(x1 - x0), float(y1 - y0)))
        if image is None:
            return None, new
        d = self.d
        self._map = None if ch is None else d.coarse_map(ch)
        q = d.grid.astype(float)                       # output points of the coarse grid

        # the photo's depth is the truth's up to the tilt the neck channels gave it (a plane, fitted
        # on the landmarks), so picture and truth turn alike
        gap = l3[:, 2] - (self.z0 - d.sample(d.depth_c, self._photo(lm2)) * self.s)
        plane, *_ = np.linalg.lstsq(np.column_stack([np.ones(len(lm2)), lm2]), gap, rcond=None)

        def forward(pts: np.ndarray) -> np.ndarray:    # a source point of the head to where it is seen
            depth = d.sample(d.depth_c, self._photo(pts)) * self.s - plane[0] - pts @ plane[1:]
            return self._turned(pts, depth, rot, pivot)

        # start from the exact inverse for a flat face (the plane through the landmarks' centroid,
        # facing the camera before the turn): close everywhere but at the nose
        rays = np.concatenate([(q - self.c) / self.f, np.ones(q.shape[:-1] + (1,))], -1)
        n = rot[:, 2]
        p0 = (l3.mean(axis=0) - pivot) @ rot.T + pivot
        on_plane = rays * ((n @ p0) / (rays @ n))[..., None]
        back = (on_plane - pivot) @ rot + pivot
        src = self.c + self.f * back[..., :2] / back[..., 2:3]
        # then Newton (Jacobians by central differences of one pixel, steps of at most TURN_STEP_PX,
        # so that a fold is not jumped across); the map is blended into the still background by the
        # head weight at the source, as the deformer's neck does it
        ex, ey = np.array([1.0, 0.0]), np.array([0.0, 1.0])
        for _ in range(TURN_ITERATIONS):
            res = q - forward(src)
            jx = (forward(src + ex) - forward(src - ex)) / 2.0
            jy = (forward(src + ey) - forward(src - ey)) / 2.0
            det = jx[..., 0] * jy[..., 1] - jy[..., 0] * jx[..., 1]
            det = np.where(np.abs(det) < 0.05, 0.05, det)       # a fold of the turned face: step slowly
            step = np.stack([jy[..., 1] * res[..., 0] - jy[..., 0] * res[..., 1],
                             jx[..., 0] * res[..., 1] - jx[..., 1] * res[..., 0]], -1) / det[..., None]
            src = src + np.clip(step, -TURN_STEP_PX, TURN_STEP_PX)
        w = d.sample(d.weight, self._photo(src))[..., None]
        src = q + w * (src - q)
        full = cv2.resize(src.astype(np.float32), (CAMERA.width, CAMERA.height), interpolation=cv2.INTER_LINEAR)
        return cv2.remap(image, full, None, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE), new


class FaceWarp:
    """The identity's change of face geometry as an exact, invertible map of image points.

    In the neutral face's own coordinates (x from the face's midline, y from the nose base): below
    the nose ``y`` is scaled by ``nose_chin``; ``x`` is scaled by ``eye_spacing`` at and above the
    eyes, by ``mouth_width`` at and below the mouth, linearly in between; then the whole face is
    scaled by ``scale`` about the nose base and shifted.  :meth:`forward` moves landmarks;
    the pixel maps for ``cv2.remap`` use the inverse, computed once."""

    def __init__(self, ident: Identity, landmarks: np.ndarray, width: int, height: int):
        lm = np.asarray(landmarks, dtype=float)
        self.p = ident
        self.cx = float(lm[27, 0])
        self.y_nose = float(lm[33, 1])
        self.y_eye = float(lm[36:48, 1].mean())
        self.y_mouth = float(lm[[48, 54], 1].mean())
        ys, xs = np.mgrid[0:height, 0:width].astype(np.float32)
        sx, sy = self.inverse(xs.astype(float), ys.astype(float))
        self.map1, self.map2 = cv2.convertMaps(sx.astype(np.float32), sy.astype(np.float32), cv2.CV_16SC2)

    def _sx(self, y: np.ndarray) -> np.ndarray:
        t = np.clip((y - self.y_eye) / max(self.y_mouth - self.y_eye, 1.0), 0.0, 1.0)
        return self.p.eye_spacing + (self.p.mouth_width - self.p.eye_spacing) * t

    def forward(self, pts: np.ndarray) -> np.ndarray:
        x, y = pts[:, 0].astype(float), pts[:, 1].astype(float)
        x1 = self.cx + (x - self.cx) * self._sx(y)
        y1 = np.where(y > self.y_nose, self.y_nose + (y - self.y_nose) * self.p.nose_chin, y)
        s, (dx, dy) = self.p.scale, self.p.shift
        return np.column_stack([self.cx + (x1 - self.cx) * s + dx, self.y_nose + (y1 - self.y_nose) * s + dy])

    def inverse(self, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        s, (dx, dy) = self.p.scale, self.p.shift
        x1 = self.cx + (x - dx - self.cx) / s
        y1 = self.y_nose + (y - dy - self.y_nose) / s
        y0 = np.where(y1 > self.y_nose, self.y_nose + (y1 - self.y_nose) / self.p.nose_chin, y1)
        return self.cx + (x1 - self.cx) / self._sx(y0), y0

    def apply(self, image: np.ndarray) -> np.ndarray:
        return cv2.remap(image, self.map1, self.map2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


def parse_spec(spec: str) -> dict[str, Any]:
    if not (spec == PREFIX or spec.startswith(PREFIX + ":")):
        raise UserError(f"camera spec {spec!r} is not a sim-person (expected 'sim-person[:identity=1,seed=0,...]')")
    out: dict[str, Any] = {}
    for part in filter(None, (p.strip() for p in spec[len(PREFIX) + 1:].split(","))):
        if "=" not in part:
            raise UserError(f"camera {spec!r}: {part!r} is not key=value; options: {', '.join(OPTIONS)}")
        key, text = (s.strip() for s in part.split("=", 1))
        if key not in OPTIONS:
            raise UserError(f"camera {spec!r}: unknown option {key!r}; options: {', '.join(OPTIONS)}")
        try:
            out[key] = OPTIONS[key].parse(text)
        except UserError as exc:
            raise UserError(f"camera {spec!r}: {exc}") from None
    if "away" in out:
        out["away"] = _intervals(out["away"], spec)
    fps = out.get("fps", FPS.default)
    if out.get("hold", OPTIONS["hold"].default) < 1.0 / fps:
        raise UserError(f"camera {spec!r}: hold must be at least one frame (1/fps = {1.0 / fps:.4g} s), "
                        f"got {out['hold']:g}")
    return out


def _intervals(text: str, spec: str) -> list[tuple[float, float]]:
    spans = []
    for part in filter(None, text.split(";")):
        try:
            a, b = (float(v) for v in part.split("-"))
        except ValueError:
            raise UserError(f"camera {spec!r}: away={part!r} is not START-END in seconds") from None
        spans.append((a, b))
    return spans


class SimPerson(FrameSource):
    """See the module docstring."""

    kind = "sim-person"
    frame_count = None
    carries_truth = True

    def __init__(self, head: Head, clock, identity: int = 0, seed: int = 0, neutral: float = 3.0, hold: float = 1.0,
                 neutral_ratio: float = 0.2, neck: float = 0.25, yaw: float = 0.0, pitch: float = 0.0,
                 away: list[tuple[float, float]] | None = None,
                 frames: int | None = None, fps: float = CAMERA.fps, noise: float = CAMERA.noise,
                 render: int = 1):
        self.head = head
        self.clock = clock
        self.world = SimWorld(head, clock=clock, seed=1000 + int(seed))
        self.ident = identity_params(int(identity))
        self.identity = int(identity)
        self.fps = float(fps)
        self.period = 1.0 / self.fps
        self.renderer = Renderer(shared_deformer(), dataclasses.replace(CAMERA, noise=float(noise), fps=self.fps),
                                 seed=seed)
        self.warp = FaceWarp(self.ident, shared_deformer().face.landmarks, CAMERA.width, CAMERA.height) \
            if self.ident.changes_geometry else None
        self._rng = np.random.default_rng([int(seed), 0x5E7])
        self.t0 = clock.now()
        self._next_pose = self.t0 + float(neutral)
        self.hold, self.neutral_ratio, self.neck = float(hold), float(neutral_ratio), float(neck)
        self.away = list(away or [])
        self.limit = frames
        self.truth_names = list(head.names)
        self._learned = [head.index(n) for n in head.learned_names]
        self._neck = [i for i, a in enumerate(head.actuators) if a.group == "neck"]
        self._index = 0
        self._next_due = -math.inf
        self.world.command(head.neutral)
        self._offset = np.zeros(len(CHANNELS))
        for name, deg, full in zip(NECK_CHANNELS, self.ident.pose_deg, self._full_neck_deg()):
            self._offset[CH[name]] = deg / full
        self.sweep = HeadSweep(float(yaw), float(pitch), int(seed))
        self.turn = HeadTurn(shared_deformer(), self.warp) if self.sweep.moves else None
        self._blank: np.ndarray | None = None
        self.render = bool(render)
        self._tiny = np.zeros((8, 8, 3), np.uint8)

    @staticmethod
    def _full_neck_deg() -> tuple[float, float, float]:
        p = shared_deformer().p
        return p.yaw_deg, p.pitch_deg, p.roll_deg

    def describe(self) -> str:
        turn = f", head sweep +-{self.sweep.yaw:g} yaw +-{self.sweep.pitch:g} pitch" if self.sweep.moves else ""
        return f"sim-person (identity {self.identity}, {self.fps:g} fps{turn})"


    def _schedule(self, t: float) -> None:
        while t >= self._next_pose:
            pose = self.head.neutral.copy()
            if self._rng.random() >= self.neutral_ratio:
                for i in self._learned:
                    a = self.head.actuators[i]
                    pose[i] = self._rng.uniform(a.min, a.max)
                for i in self._neck:
                    a = self.head.actuators[i]
                    half = min(a.max - a.neutral, a.neutral - a.min)
                    pose[i] = a.neutral + self._rng.uniform(-1, 1) * self.neck * half
            self.world.actuators.command(pose, self._next_pose)
            self._next_pose += self.hold * self._rng.uniform(0.6, 1.4)

    def read(self) -> Frame | None:
        if self.limit is not None and self._index >= self.limit:
            return None
        now = self.clock.now()
        if not self.clock.virtual and now < self._next_due:
            self.clock.sleep(self._next_due - now)
            now = self.clock.now()
        self._schedule(now)
        positions = self.world.positions(now)
        truth_values = {n: float(v) for n, v in zip(self.truth_names, positions)}
        rel = now - self.t0
        sweep = self.sweep.at(rel)
        if any(a <= rel < b for a, b in self.away):
            image, truth = self._no_face(now)
        else:
            ch = self.world.channels(now)
            ch = np.where(EXPRESSION, ch * self.ident.amplitude, ch) + self._offset
            if self.render:
                image, geo = self.renderer.render(ch, t=now, frame_index=self._index)
            else:
                image, geo = self._tiny, geometry_only(self.renderer.deformer, ch)
            truth = self.world.observation(ch, geo, now, frame=self._index)
            if self.warp is not None:
                if self.render:
                    image = self.warp.apply(image)
                truth = self._warp_truth(truth)
            if self.turn is not None:
                yaw, pitch = sweep
                image, truth = self.turn.apply(image if self.render else None, truth, yaw, pitch, ch)
                if not self.render:
                    image = self._tiny
        frame = Frame(image=image, t=now, index=self._index, truth=truth,
                      meta={"camera": "sim-person", "identity": self.identity, "truth_values": truth_values,
                            "sweep_deg": sweep})
        self._index += 1
        self._next_due = next_due(self._next_due, now, self.period)
        if self.clock.virtual:
            self.clock.sleep(self.period)
        return frame

    def _no_face(self, now: float) -> tuple[np.ndarray, Observation]:
        if not self.render:
            return self._tiny, Observation.failed(frame=self._index, timestamp=now)
        if self._blank is None:
            img = np.empty((CAMERA.height, CAMERA.width, 3), np.uint8)
            img[:] = self.renderer.base[5, 5]     # the photo's background colour
            self._blank = img
        return self._blank.copy(), Observation.failed(frame=self._index, timestamp=now)

    def _warp_truth(self, obs: Observation) -> Observation:
        """The truth moved like the pixels: 2D landmarks through the warp, 3D ones put back on the
        camera rays at their depth."""
        l2 = self.warp.forward(obs.landmarks_2d)
        z = obs.landmarks_3d[:, 2]
        f, cx, cy = CAMERA.focal_px, CAMERA.width / 2, CAMERA.height / 2
        l3 = np.column_stack([(l2[:, 0] - cx) * z / f, (l2[:, 1] - cy) * z / f, z])
        x0, y0 = l2.min(axis=0)
        x1, y1 = l2.max(axis=0)
        return dataclasses.replace(obs, landmarks_2d=l2, landmarks_3d=l3,
                                   face_box=(float(x0), float(y0), float(x1 - x0), float(y1 - y0)))


def accepts(spec: str) -> bool:
    return spec == PREFIX or spec.startswith(PREFIX + ":")


def open_person(spec: str, head: Head | None = None, transport: Transport | None = None, **options: Any) -> SimPerson:
    opts = parse_spec(spec)
    from . import simulated_head

    clock = transport.clock if transport is not None else options.get("clock") or VirtualClock()
    return SimPerson(simulated_head(), clock, **opts)


KIND = FrameSourceKind(
    name="sim-person",
    description="a simulated person with known actuator values, for measuring mirror mode "
                "(spec sim-person[:identity=I,seed=S,yaw=DEG,pitch=DEG,neutral=T,hold=T,away=T0-T1,frames=N])",
    accepts=accepts,
    open=open_person,
    live=True,
    standalone=True,
)

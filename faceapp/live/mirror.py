"""The mirror loop: a human face drives the robot head.

Per frame, each stage a small callable timed on its own (wall time, ``time.perf_counter``; safety
and send in CPU time, see below):

    frame source -> extract -> align (+ features) -> predict -> smooth -> safety -> send

The frames come from a :class:`~faceapp.live.feed.Feed` (the newest frame of a live camera, never a
backlog; every frame of a recording, paced on the clock).  Everything that waits asks the loop's
clock (the transport's), so the same loop runs headless, in tests on a virtual clock and under the
GUI (which iterates :meth:`MirrorLoop.frames` on a worker thread and shows each :class:`MirrorRow`).

- **Calibration**: when the alignment (or ``--neck``) needs the human's neutral face and none was
  given, the first ``calibrate_frames`` frames with a face are averaged into it while the robot
  holds neutral.  A source that says another person took over (``frame.meta["new_face"]``, an
  OpenFace CSV whose ``face_id`` changes) starts a new calibration.  A session that ends before its
  calibration completed never moved the head: :meth:`MirrorLoop.summary` says ``calibrated: false``
  with a warning.
- **What counts as a face**: a frame whose observation has ``success`` and finite values of every
  group the model and the alignment use, with 3D landmarks that span a face (not all in one point,
  :func:`~faceapp.live.alignment.face_problem`); anything else is a frame without a face.  A source
  that knows its columns (``source.groups``) is refused at once when a group is missing.
- **Face lost**: the last command is held (and re-sent, so the transport's watchdog stays fed) for
  ``hold`` seconds, then the head eases to neutral and the smoothing forgets the past; when the face
  comes back the loop simply goes on (the safety stage ramps the head out of neutral).
- **End**: the source ends, ``frames`` is reached, ``stop`` is set (Ctrl-C) or the transport fails:
  the loop eases the head to neutral (not possible when the transport itself failed: then it says
  so) and :meth:`MirrorLoop.summary` tells why it ended.  A network source (one with ``counters()``,
  :mod:`faceapp_cameras.netsource`) is closed by the loop as it ends, so the summary's ``packets``
  (received, frames, no_face, dropped, malformed, idle) and the warnings the source gives on closing
  are final.
- **safety and send**: every command goes through ``transport.send``, whose safety stage clamps,
  slew-limits and applies the prevent rules.  The transport reports what each ``send`` cost
  (:attr:`~faceapp.hardware.transport.Transport.last_send`, a
  :class:`~faceapp.hardware.transport.SendTiming`): the safety stage's part is ``t_safety_ms``, and
  ``t_send_ms`` is the rest of ``send``.  These two are the loop thread's CPU time
  (``time.thread_time``), not wall time: ``send`` takes the transport's lock, which a timer thread
  may hold while it writes a step, and on a real clock it may start that thread; under a busy GUI
  either wait is the GIL's or another thread's time, not what the stage costs (wall-timed, the
  simulated head's send read 100-820 ms, issue 24).
"""
from __future__ import annotations

import statistics
import threading
import time
from dataclasses import dataclass, field
from typing import Any, Callable, Iterator

import numpy as np

from faceapp.data.featurecolumns import GROUPS, describe_columns
from faceapp.data.observation import Observation
from faceapp.features.descriptors import DESCRIPTORS, descriptor_correlations, descriptors
from faceapp.hardware.head import Head
from faceapp.hardware.transport import Transport
from faceapp.learn.modelfile import Model
from faceapp.live.alignment import Alignment, Context, NeutralFace, face_problem
from faceapp.live.au_route import AuRoute, make_route, signal_source
from faceapp.live.feed import PREPARED, Feed
from faceapp.live.mirror_files import STAGES, MirrorFiles
from faceapp.live.mirror_settings import MirrorSettings
from faceapp.live.neck import NeckLink, neck_links, neck_values
from faceapp.live.smoothing import make_smoother
from faceapp.util.clock import Clock
from faceapp.util.errors import TransportError, UserError


@dataclass
class MirrorRow:
    """One human frame as the loop handled it."""

    frame: int
    timestamp: float
    success: bool
    state: str                         # calibrating | mirroring | holding | neutral
    times: dict[str, float | None]     # ms per stage (None: the stage did not run)
    command: np.ndarray                # what the loop commanded, channel order
    truth: dict[str, float] | None
    human: Observation
    robot: Observation | None = None
    image: np.ndarray | None = None    # the human frame's picture (not copied), for a live view


@dataclass
class _Acc:
    """What the summary needs, gathered per row (the rows themselves are not kept)."""

    times: dict[str, list[float]] = field(default_factory=lambda: {s: [] for s in STAGES})
    cmd: list[np.ndarray] = field(default_factory=list)
    truth: list[np.ndarray] = field(default_factory=list)
    human_d: list[np.ndarray] = field(default_factory=list)
    robot_d: list[np.ndarray] = field(default_factory=list)
    frames: int = 0
    faces: int = 0


def robot_neutral(model: Model) -> NeutralFace | None:
    raw = model.meta.get("neutral")
    return NeutralFace.from_dict(raw, source="model file") if raw else None


def model_ranges(model: Model) -> tuple[np.ndarray, np.ndarray] | None:
    r = model.meta.get("feature_ranges")
    if not r:
        return None
    return np.asarray(r["min"], dtype=float), np.asarray(r["max"], dtype=float)


class MirrorLoop:
    """One mirror session; see the module docstring.

    ``source`` is a :class:`~faceapp.hardware.camera.FrameSource`; frames may carry
    ``meta["observation"]`` (an OpenFace CSV row: the extractor is skipped) and
    ``meta["truth_values"]`` (a simulated person's actuator values).  ``extractor`` may be ``None``
    when every frame carries its observation.  ``robot_view`` (e.g. the simulated transport's
    ``observe``) returns the robot's face after each command.  ``files`` receives every row.
    """

    def __init__(self, model: Model, head: Head, transport: Transport, source: Any, extractor: Any,
                 settings: MirrorSettings, clock: Clock | None = None, human_neutral: NeutralFace | None = None,
                 robot_view: Callable[[], Observation | None] | None = None, files: MirrorFiles | None = None,
                 stop: threading.Event | None = None, feed: Feed | None = None):
        self.model, self.head, self.transport = model, head, transport
        self.extractor = extractor
        self.settings = settings.check()
        self.clock = clock or transport.clock
        self.stop = stop or threading.Event()
        self.files = files
        self.robot_view = robot_view
        # an extractor in its own process works on the next frame while this thread handles the
        # last one (see Feed's "prepare"); one in this process would only contend for the GIL
        ahead = self._extract_timed if getattr(extractor, "runs_apart", False) else None
        self.feed = feed or Feed(source, self.clock, stop=self.stop, prepare=ahead)
        missing = [a for a in model.actuators if a not in head.names]
        if missing:
            raise UserError(f"head {head.name!r} has no actuator(s) {', '.join(missing)} that the model drives")
        self._learned = np.array([head.index(a) for a in model.actuators], dtype=np.int64)
        self._lo = head.mins[self._learned]
        self._hi = head.maxs[self._learned]
        self.neck: list[NeckLink] = neck_links(head) if settings.neck else []
        self._neck_idx = np.array([head.index(n.actuator) for n in self.neck], dtype=np.int64)
        self.alignment = Alignment(settings.alignment)
        # the route (faceapp.live.au_route): None is the geometric route (alignment + the model's features)
        self.signals_from = signal_source(source, extractor)
        """The source, or the extractor that declares what its faces carry (``landmarker``)."""
        self.route: AuRoute | None = make_route(settings.route, model, self.signals_from,
                                                tuple(getattr(model._kind, "groups", ())))  # noqa: SLF001
        if self.route is not None and self.neck:
            raise UserError("--neck needs the geometric route (the neck follows the head pose against the "
                            "calibrated neutral face); use --route geometric, or mirror without --neck")
        self.smoother = make_smoother(settings.smoothing, settings.ema_tau, settings.min_cutoff, settings.beta,
                                      settings.d_cutoff, prefiltered=self.route is not None and self.route.prefiltered)
        self.robot_neutral = robot_neutral(model)
        self.human_neutral = human_neutral
        self.needs_calibration = (self.route is None and (self.alignment.needs_human or bool(self.neck))
                                  and human_neutral is None)
        self._calib: list[Observation] = []
        self.calibration_frames = 0
        self.calibrations = 0
        self.warnings: list[str] = list(getattr(source, "warnings", None) or ())
        self._source_warnings_seen = len(self.warnings)   # the source's later ones are read at the end
        self.needs = self._needed_groups(model) if self.route is None else self.route.needs
        if self.route is None:
            self._check_groups(source)
        elif files is not None and self.route.signal == "blendshapes":
            files.human_blendshapes()
        self.unusable_faces = 0     # frames with success but no usable face (NaN, all in one point)
        self.mirrored = 0           # frames the model drove the head
        kind = model._kind   # noqa: SLF001 - which groups the model's features come from
        self._lengths = "landmarks_3d" in getattr(kind, "groups", ("landmarks_3d",))
        self._neutral_cmd = head.neutral.copy()
        self._last_cmd: np.ndarray | None = None
        self._last_face_t: float | None = None
        self._eased = True          # the head starts at (or is sent to) neutral
        self._acc = _Acc()
        self.ended = ""
        self.error: str | None = None
        self.eased_at_end = False
        if not self.needs_calibration and self.route is None:
            self._start_alignment()

    def recalibrate(self) -> None:
        """Take the human's neutral face again from the next frames (call it between two frames,
        e.g. from ``on_row``): the head holds neutral meanwhile, as at the start."""
        self._calib = []
        self.needs_calibration = True
        self.smoother.reset()      # the head holds neutral meanwhile: the filter's past is gone

    def _needed_groups(self, model: Model) -> tuple[str, ...]:
        """The observation groups this session uses: the model's features', plus the 3D landmarks and
        pose that the calibration and the landmark alignments read, and the pose for the neck."""
        needs = list(getattr(model._kind, "groups", ()))  # noqa: SLF001
        if self.alignment.needs_robot or self.needs_calibration:
            needs += ["landmarks_3d", "pose"]
        if self.neck:
            needs.append("pose")
        return tuple(g for g in GROUPS if g in needs)

    def _check_groups(self, source: Any) -> None:
        """Refuse, before any frame, a source whose columns lack a group this session needs."""
        have = getattr(source, "groups", None)
        if have is None:
            return
        missing = [c for g in self.needs if g not in have for c in GROUPS[g]]
        if missing:
            name = getattr(source, "path", None) or source.describe()
            hint = ("; --route au (or auto) mirrors from its AU intensities" if "aus" in have
                    and self.model.au_route is not None else "")
            raise UserError(f"{name}: missing column(s) {describe_columns(missing)}, which the "
                            f"{self.model.feature_kind} features and the {self.alignment.name} alignment need"
                            + hint)

    def _usable(self, obs: Observation) -> bool:
        """A face the session can use (see the module docstring)."""
        if self.route is not None:
            return self.route.usable(obs)
        arrays = {"aus": ("aus",), "landmarks_2d": ("landmarks_2d",), "landmarks_3d": ("landmarks_3d",),
                  "pose": ("pose_t", "pose_r")}
        for g in self.needs:
            for a in arrays.get(g, ()):
                if not np.isfinite(np.asarray(getattr(obs, a), dtype=float)).all():
                    return False
        if "landmarks_3d" in self.needs and face_problem(obs.landmarks_3d) is not None:
            return False
        return True

    # -- stages -----------------------------------------------------------------------------------
    def _start_alignment(self) -> None:
        self.alignment.start(Context(features=self.model.features, robot=self.robot_neutral,
                                     human=self.human_neutral, ranges=model_ranges(self.model),
                                     lengths=self._lengths))

    def _extract(self, frame: Any) -> Observation:
        obs = frame.meta.get("observation") if getattr(frame, "meta", None) else None
        if isinstance(obs, Observation):
            return obs
        if self.extractor is None:
            raise UserError("this source gives images but no extractor was chosen")
        return self.extractor.extract(frame)

    def _extract_timed(self, frame: Any) -> tuple[Observation, float]:
        """The frame's face and the milliseconds it took."""
        t0 = time.perf_counter()
        obs = self._extract(frame)
        return obs, (time.perf_counter() - t0) * 1000.0

    def _predict(self, x: np.ndarray, obs: Observation) -> np.ndarray:
        y = self.model.predict(x) if self.route is None else self.route.predict(x)
        y = np.clip(y, self._lo, self._hi)
        cmd = self._neutral_cmd.copy()
        cmd[self._learned] = y
        if self.neck and np.isfinite(obs.pose_r).all():
            vals = neck_values(self.neck, obs.pose_r, self.human_neutral.pose_r)
            cmd[self._neck_idx] = [vals[n.actuator] for n in self.neck]
        return cmd

    def _send(self, cmd: np.ndarray, times: dict[str, float | None]) -> None:
        self.transport.send(cmd)
        timing = self.transport.last_send      # the transport times itself (CPU time, see there)
        times["safety"] = timing.safety_ms
        times["send"] = max(timing.total_ms - timing.safety_ms, 0.0)

    def _ease(self) -> None:
        self.transport.ease_to_neutral()
        self._eased = True
        self.smoother.reset()

    # -- the loop ---------------------------------------------------------------------------------
    def frames(self) -> Iterator[MirrorRow]:
        """Run the session, yielding each processed frame; ends (easing the head to neutral) when
        the source ends, ``frames`` is reached, :attr:`stop` is set or the transport fails."""
        self.feed.start()
        try:
            self.transport.arm_watchdog(True)
            self.transport.send(self._neutral_cmd)
            n = 0
            while True:
                if self.stop.is_set():
                    self.ended = "stopped"
                    break
                if self.settings.frames and n >= self.settings.frames:
                    self.ended = "frames"
                    break
                frame = self.feed.next()
                if frame is None and self.stop.is_set():
                    self.ended = "stopped"
                    break
                if frame is None:
                    self.ended = "source ended"
                    if self.feed.error is not None:
                        self.ended = "source failed"
                        err = self.feed.error
                        self.error = str(err) if isinstance(err, UserError) else f"{type(err).__name__}: {err}"
                    break
                row = self._process(frame)
                n += 1
                self._record(row)
                yield row
                if self.transport.error is not None:
                    raise self.transport.error
        except TransportError as exc:
            self.ended = "transport failed"
            self.error = str(exc)
        finally:
            self.feed.close()
            try:
                self._finish()              # the head first
            finally:
                self._close_counting_source()

    def run(self, on_row: Callable[[MirrorRow], None] | None = None) -> dict[str, Any]:
        """Run to the end; returns :meth:`summary`."""
        for row in self.frames():
            if on_row is not None:
                on_row(row)
        return self.summary()

    def _process(self, frame: Any) -> MirrorRow:
        times: dict[str, float | None] = {s: None for s in STAGES}
        t_all = time.perf_counter()
        meta = getattr(frame, "meta", None) or {}
        obs, times["extract"] = meta[PREPARED] if PREPARED in meta else self._extract_timed(frame)
        now = float(frame.t)
        truth = meta.get("truth_values")
        face = bool(obs.success) and self._usable(obs)
        if obs.success and not face:
            self.unusable_faces += 1
        if meta.get("new_face") and self.route is not None:
            self.route.reset()          # another person: their AU ranges are read afresh
        elif meta.get("new_face") and (self.alignment.needs_human or self.neck) and not self.settings.neutral:
            self.recalibrate()
        if self.needs_calibration:
            state = "calibrating"
            if face:
                self._calib.append(obs)
            if len(self._calib) >= self.settings.calibrate_frames:
                self.human_neutral = NeutralFace.from_observations(self._calib)
                self.calibration_frames = len(self._calib)
                self._calib = []
                self.needs_calibration = False
                self.calibrations += 1
                self._start_alignment()
            cmd = self._neutral_cmd.copy()
            self._send(cmd, times)
        else:
            cmd = None
            if face:
                t0 = time.perf_counter()
                if self.route is not None:
                    x = self.route.features(obs)
                else:
                    x = self.alignment.features(self.model.features(self.alignment.observation(obs)))
                times["align"] = (time.perf_counter() - t0) * 1000.0
                if np.isfinite(x).all():
                    t0 = time.perf_counter()
                    raw = self._predict(x, obs)
                    times["predict"] = (time.perf_counter() - t0) * 1000.0
                    t0 = time.perf_counter()
                    cmd = self.smoother(raw, now)
                    times["smooth"] = (time.perf_counter() - t0) * 1000.0
            if cmd is not None:
                state = "mirroring"
                self.mirrored += 1
                self._last_cmd, self._last_face_t, self._eased = cmd, now, False
                self._send(cmd, times)
            elif not self._eased and self._last_face_t is not None and now - self._last_face_t <= self.settings.hold:
                state = "holding"
                cmd = self._last_cmd
                self._send(cmd, times)
            else:
                state = "neutral"
                if not self._eased:
                    self._ease()
                cmd = self._neutral_cmd.copy()
        done = [v for k, v in times.items() if v is not None and k != "total"]
        times["total"] = sum(done) if done else (time.perf_counter() - t_all) * 1000.0
        robot = self.robot_view() if self.robot_view is not None else None
        return MirrorRow(int(getattr(frame, "index", 0)), now, face, state, times, np.asarray(cmd, dtype=float),
                         dict(truth) if truth else None, obs, robot, getattr(frame, "image", None))

    def _record(self, row: MirrorRow) -> None:
        acc = self._acc
        acc.frames += 1
        acc.faces += int(row.success)
        for s, v in row.times.items():
            if v is not None:
                acc.times[s].append(v)
        # every alignment is scored on the same frames: those after the first calibrate_frames
        if acc.frames > self.settings.calibrate_frames and row.state != "calibrating" and row.truth is not None:
            names = self._scored_names()
            acc.cmd.append(row.command[[self.head.index(a) for a in names]])
            acc.truth.append(np.array([row.truth.get(a, np.nan) for a in names], dtype=float))
        if row.robot is not None:
            acc.human_d.append(self.route.human_descriptors(row.human)
                               if self.route is not None and self.route.signal == "blendshapes"
                               else descriptors([row.human])[0])
            acc.robot_d.append(descriptors([row.robot])[0])
        if self.files is not None:
            self.files.write(row.frame, row.timestamp, row.success, row.times, row.command, row.truth, row.human,
                             row.robot)

    def _scored_names(self) -> list[str]:
        return list(self.model.actuators) + [n.actuator for n in self.neck]

    def _close_counting_source(self) -> None:
        """A source that counts what it received (the network sources' ``counters()``) stops
        receiving when the session ends: the summary's ``packets`` and the source's closing words
        (its warnings, e.g. malformed packets) are then final.  The session closes it again later,
        which such a source allows."""
        source = self.feed.source
        if callable(getattr(source, "counters", None)) and callable(getattr(source, "close", None)):
            try:
                source.close()
            except Exception as exc:  # noqa: BLE001 - closing must not hide how the session ended
                self.warnings.append(f"the source did not close cleanly: {type(exc).__name__}: {exc}")

    def _finish(self) -> None:
        if self.ended == "transport failed":
            self.eased_at_end = False
            return
        try:
            self._ease()
            self.transport.wait_settled()
            self.eased_at_end = True
        except TransportError as exc:
            self.error = self.error or str(exc)
            self.eased_at_end = False

    # -- results ----------------------------------------------------------------------------------
    def all_warnings(self) -> list[str]:
        """The source's warnings (also those it gave after the start, e.g. when it closed), then what
        the session itself noticed."""
        later = list(getattr(self.feed.source, "warnings", None) or ())[self._source_warnings_seen:]
        out = list(self.warnings) + [w for w in later if w not in self.warnings]
        if self.ended == "source failed":
            out.append(f"the source failed after {self._acc.frames} frame(s), before its end: {self.error}")
        if self.feed.retimed:
            out.append("frame times repaired (" + ", ".join(f"{n} {why}" for why, n in self.feed.retimed.items())
                       + "): each put one frame after the frame before")
        if self.unusable_faces:
            out.append(f"{self.unusable_faces} frame(s) had a face whose landmarks are not usable (not finite, or "
                       "all in one point): treated as frames without a face")
        if self.needs_calibration and self.ended:
            have, need = len(self._calib), self.settings.calibrate_frames
            what = "the new calibration (the face changed)" if self.calibrations else "calibration"
            out.append(f"{what} did not complete: the session ended after {have} of the {need} "
                       f"frames with a face it needs, so the head {'stayed at' if not self.mirrored else 'went to'} "
                       "neutral (use a longer recording, a smaller --calibrate-frames, or --neutral FILE)")
        return out

    def summary(self) -> dict[str, Any]:
        acc = self._acc
        out: dict[str, Any] = {
            "frames": acc.frames, "frames_with_face": acc.faces, "calibration_frames": self.calibration_frames,
            "ended": self.ended or "running", "error": self.error, "eased_to_neutral": self.eased_at_end,
            "route": "geometric" if self.route is None else self.route.name,
            "alignment": self.alignment.name if self.route is None else "au-range",
            "alignment_state": (self.route.state() if self.route is not None else
                                self.alignment.state() if self.alignment.started else {}),
            "smoothing": self.smoother.name, "neck": bool(self.neck),
            "dropped_frames": self.feed.dropped, "skipped_frames": self.feed.skipped,
            "behind_max_s": round(self.feed.behind_max, 3),
            "calibrated": not self.needs_calibration, "calibrations": self.calibrations,
            "frames_mirrored": self.mirrored, "warnings": self.all_warnings(),
            "latency_ms": {s: _stats(v) for s, v in acc.times.items()},
        }
        counters = getattr(self.feed.source, "counters", None)
        if callable(counters):   # a network source: packets received, frames, no_face, dropped, malformed, idle
            out["packets"] = dict(counters())
        if acc.truth:
            names = self._scored_names()
            c, t = np.array(acc.cmd), np.array(acc.truth)
            ok = np.isfinite(t).all(axis=1)
            c, t = c[ok], t[ok]
            if len(t):
                rmse = np.sqrt(((c - t) ** 2).mean(axis=0))
                base = np.sqrt(((t - t.mean(axis=0)) ** 2).mean(axis=0))
                out["rmse"] = {a: round(float(v), 3) for a, v in zip(names, rmse)}
                out["rmse_mean"] = round(float(rmse.mean()), 3)
                out["baseline_rmse"] = {a: round(float(v), 3) for a, v in zip(names, base)}
                out["baseline_rmse_mean"] = round(float(base.mean()), 3)
                out["rmse_frames"] = int(len(t))
        if acc.robot_d:
            corr = descriptor_correlations(np.array(acc.human_d), np.array(acc.robot_d))
            # None where r is undefined (no face, or a descriptor that never moved): summary.json stays JSON
            out["descriptor_r"] = {k: round(v, 4) if np.isfinite(v) else None for k, v in corr.items()}
            out["descriptors"] = list(DESCRIPTORS)
            if self.route is not None and self.route.signal == "blendshapes":
                out["descriptors_human"] = "blendshape sums (au_map.toml [descriptors])"
        return out


def _stats(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"median": None, "p95": None, "n": 0}
    arr = np.asarray(values)
    return {"median": round(float(statistics.median(values)), 4), "p95": round(float(np.percentile(arr, 95)), 4),
            "n": int(arr.size)}

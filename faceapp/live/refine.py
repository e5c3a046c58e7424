"""Closed-loop refinement of computed expressions: watch the face the head makes, measure the AUs it
shows, correct the pose toward the target AUs, a few rounds.

A computed pose (``paper`` or ``solve``) is only as good as the models behind it: the forward model's
prediction of the AUs of a pose is off by its fitting error, and the paper's inverse model more so.
Refinement closes the loop through the head's own camera (the simulated head's ``sim`` camera with
noise and flicker off; a real head's recording camera), the way :func:`~faceapp.live.emotions.
measure_change` measures a pose: a fresh extractor sees the neutral frame
:data:`~faceapp.live.emotions.NEUTRAL_FRAMES` times, then the pose.

Each AU is taken as its **level** as in the ``solve`` method (0 at its training minimum, 1 at its
maximum).  The **goal** of an expression's reachable AUs is its weight (1 for a single expression),
every other AU the head moves has goal 0.  The reported **distance** of a shown face is the
weighted mean ``|level - goal|`` over the AUs the head moves, weight 1 on the reachable target AUs
and :data:`OTHER_WEIGHT` on the others (levels clipped to [0, 1.5]: past the goal an AU is
overshot, not better); ``others`` is the mean level of the moved non-target AUs that rose.

One round (after round 0, the computed pose as it is):

1. the **model's error at the pose** is measured: ``bias = shown AUs - forward model's AUs`` (the
   first-order correction of iterative learning control / modifier adaptation);
2. the distance's own terms (each target AU's level minus its goal), the other moved AUs' levels
   (weight :data:`OTHER_WEIGHT`) and solve's pull toward neutral are minimised over the forward
   model plus that bias, by bounded least squares, inside a trust box of
   :data:`STEP` (fraction of each actuator's range) around the best pose so far and within the
   actuator limits: the local gradient of the forward model, a bounded step;
3. the candidate is sent through the transport (its safety stage ramps and clamps it), filmed and
   measured; if its distance is lower than the best so far it becomes the best pose, otherwise the
   model's gradient along that step is corrected by what the face did (Broyden's rank-one update)
   and a step in a smaller box (:data:`BACKTRACK`: a half, then a quarter) is solved and
   shown; when none of those helps, the face's own gradient is measured (each learned actuator
   moved by :data:`PROBE`, or by the shrunk trust box, in turn, and the other way when that does
   not help, each probe shown) and a step on it is shown; a probe or that step that lowers the
   distance is the round's pose.  A round none of whose poses helps keeps
   the best pose and shrinks the trust box.

So the kept pose's distance never rises, and falls in every round one of whose tries helps.

**Checked at the end.**  The face a pose shows varies from one showing to the next (the servos'
backlash and repeatability error: one pose read AU12 1.32-2.29 on the simulated head), so the kept
pose, the lowest of many single readings, reads better than it is (the winner's curse: on three
200-pose datasets its reported distance was 0.025-0.033 below fresh readings of it, on average).
So after the rounds the computed pose and the kept one are shown again :data:`VERIFY_SHOTS` times each,
interleaved, and compared on the mean distance of those fresh readings (``verified`` in the
result); when the kept pose does not read better than the computed one, the computed pose is
returned (refinement does not hand back a pose that the check reads worse than the one it was given).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from faceapp.hardware.head import Head
from faceapp.live.expressions import Blend, ExpressionTable, load_table
from faceapp.util.errors import UserError

STEP = 0.25
"""Half width of the first round's trust box, as a fraction of each actuator's range."""
BACKTRACK = (1.0, 0.5, 0.25)
"""The trust boxes of a round's tries, as fractions of its box: tried in turn until one lowers the
distance, each shown through the safety stage; after a try that does not help, the model's gradient
is corrected along the step by what the face really did (a Broyden update) before the next."""
PROBE = 0.08
"""How far (fraction of its range) each learned actuator is moved to measure the face's own
gradient, when the model's steps of a round did not help (:func:`_probe_round`)."""
MAX_ROUNDS = 20
LEVEL_CAP = 1.5
OTHER_WEIGHT = 0.3
"""Weight of the non-target AUs in the distance and in a round's step: a target AU off its goal
counts fully, another AU risen by as much counts this much (the expression's pattern is both)."""
RISE_LEVEL = 0.1
"""A non-target AU whose level exceeds this counts as risen in ``others``."""
VERIFY_SHOTS = 3
"""Fresh showings of the computed and of the kept pose each, after the rounds (module docstring)."""


@dataclass
class RefineRound:
    """One round: the pose shown (every actuator of the head), what it showed, how far from the goal."""

    index: int
    values: dict[str, float]
    au_change: dict[str, float] | None
    distance: float | None
    others: float | None
    kept: bool

    def to_dict(self) -> dict[str, Any]:
        return {"round": self.index, "distance": None if self.distance is None else round(self.distance, 4),
                "others": None if self.others is None else round(self.others, 4), "kept": self.kept,
                "values": {k: round(v, 3) for k, v in self.values.items()}}


@dataclass
class Refinement:
    """Every round of one expression; ``best`` is the index of the kept pose."""

    rounds: list[RefineRound] = field(default_factory=list)
    best: int = 0
    verified: dict[str, Any] | None = None
    """After the rounds: the mean distance of fresh readings of the computed and of the kept pose,
    how many each, and which was returned (None when no round kept a pose)."""

    @property
    def distances(self) -> list[float | None]:
        """The distance of the best pose after each round (never rising)."""
        out, best = [], None
        for r in self.rounds:
            if r.kept:
                best = r.distance
            out.append(best)
        return out

    def to_dict(self) -> dict[str, Any]:
        return {"distances": [None if d is None else round(d, 4) for d in self.distances],
                "best_round": self.best, "verified": self.verified, "rounds": [r.to_dict() for r in self.rounds]}


class Goal:
    """An expression's AU goal over the AUs the head moves (see the module docstring)."""

    def __init__(self, blend: Blend, solver: Any):
        self.blend = blend
        self.solver = solver
        data = solver.data
        self.moved = [data.aus[c] for c in solver.cols]
        weights = blend.weights()
        self.goal = np.array([weights.get(a, 0.0) for a in self.moved])
        self.target = self.goal > 0

    def levels(self, au_change: Mapping[str, float]) -> np.ndarray:
        shown = np.array([au_change.get(a, 0.0) for a in self.moved])
        return (shown - self.solver.lo) / self.solver.span

    def distance(self, au_change: Mapping[str, float] | None) -> tuple[float | None, float | None]:
        """(distance, others) of a measured AU change; (None, None) for no face or no target.

        ``distance`` is the weighted mean ``|level - goal|`` over the AUs the head moves: weight 1
        on the target AUs, :data:`OTHER_WEIGHT` on the others (whose goal is 0, so only a risen one
        counts); ``others`` is the mean level of the non-target AUs that rose."""
        if au_change is None or not self.target.any():
            return None, None
        lv = np.clip(self.levels(au_change), 0.0, LEVEL_CAP)
        t = self.target
        w = np.where(t, 1.0, OTHER_WEIGHT)
        dist = float((w * np.abs(lv - self.goal)).sum() / w.sum())
        rest = lv[~t]
        others = float(np.where(rest > RISE_LEVEL, rest, 0.0).mean()) if rest.size else 0.0
        return dist, others

    def step(self, u_best: np.ndarray, bias: np.ndarray, radius: float,
             slope: np.ndarray | None = None) -> np.ndarray:
        """The pose (scaled 0..1) that minimises the step cost (module docstring) of forward model
        + ``bias`` (+ ``slope @ (u - u_best)``, the measured correction of the model's gradient)
        inside the trust box of ``radius`` around ``u_best``."""
        from scipy.optimize import least_squares

        s = self.solver
        pull = np.sqrt(s.pull)
        lo = np.clip(u_best - radius, 0.0, 1.0)
        hi = np.clip(u_best + radius, 0.0, 1.0)
        hi = np.where(hi > lo, hi, np.minimum(lo + 1e-9, 1.0))
        lo = np.where(hi > lo, lo, hi - 1e-9)

        t = self.target

        def residuals(u: np.ndarray) -> np.ndarray:
            au = s.forward.predict_scaled(u)[0][s.cols] + bias
            if slope is not None:
                au = au + slope @ (u - u_best)
            lv = (au - s.lo) / s.span
            # the reported distance's own terms (targets toward their goal, the other AUs the head
            # moves toward rest with their lighter weight), and solve's pull toward neutral
            return np.concatenate([np.clip(lv[t], 0.0, LEVEL_CAP) - self.goal[t],
                                   OTHER_WEIGHT * np.clip(lv[~t], 0.0, LEVEL_CAP), pull * (u - s.u_neutral)])

        r = least_squares(residuals, np.clip(u_best, lo, hi), bounds=(lo, hi), method="trf")
        return r.x


Shoot = Callable[[Mapping[str, float]], "dict[str, float] | None"]
"""Show a pose (every actuator of the head) and return the AU change it shows (None: no face)."""


def verify(goal: "Goal", shoot: Shoot, computed: Mapping[str, float], kept: Mapping[str, float],
           shots: int = VERIFY_SHOTS) -> dict[str, Any]:
    """Fresh readings of both poses, interleaved (so the head's history falls on both alike), and
    which of them to return: the kept one only when its mean distance is lower."""
    got: dict[str, list[float]] = {"computed": [], "refined": []}
    for _ in range(shots):
        for name, pose in (("computed", computed), ("refined", kept)):
            d = goal.distance(shoot(pose))[0]
            if d is not None:
                got[name].append(d)
    means = {k: (float(np.mean(v)) if v else None) for k, v in got.items()}
    better = means["refined"] is not None and (means["computed"] is None
                                               or means["refined"] < means["computed"])
    return {"shots": shots, "computed": None if means["computed"] is None else round(means["computed"], 4),
            "refined": None if means["refined"] is None else round(means["refined"], 4),
            "returned": "refined" if better else "computed"}


def refine_one(blend: Blend, solver: Any, head: Head, values: Mapping[str, float], rounds: int,
               shoot: Shoot, step: float = STEP, probe: bool = True,
               verify_shots: int = VERIFY_SHOTS) -> tuple[dict[str, float], Refinement]:
    """Refine one expression's ``values`` (every actuator of ``head``) for ``rounds`` rounds with
    ``shoot``; returns the pose to use (the kept one, or the computed one when the check after the
    rounds reads it better: module docstring) and the rounds (round 0: ``values`` as they are)."""
    data = solver.data
    acts = data.actuators
    fw = solver.forward
    goal = Goal(blend, solver)
    pose = {k: float(v) for k, v in values.items()}
    change = shoot(pose)
    dist, others = goal.distance(change)
    ref = Refinement([RefineRound(0, dict(pose), change, dist, others, True)], 0)
    best_pose, best_change, best_dist = pose, change, dist
    radius = step
    for k in range(1, rounds + 1):
        if best_dist is None or best_change is None:
            break                         # no face, or nothing to reach: nothing to correct toward
        u_best = fw.scale(np.array([best_pose[a] for a in acts]))
        shown = np.array([best_change.get(a, 0.0) for a in data.aus])[solver.cols]
        bias = shown - fw.predict_scaled(u_best)[0][solver.cols]
        slope = np.zeros((len(solver.cols), len(acts)))
        # a few tries, each in a smaller box; a try that does not help still tells how the face
        # really moved along its step, and the model's gradient is corrected by that (Broyden)
        for t in BACKTRACK:
            u = goal.step(u_best, bias, radius * t, slope)
            cand = dict(best_pose)
            cand.update({a: float(v) for a, v in zip(acts, fw.lo + u * (fw.hi - fw.lo))})
            cand = {a.name: float(v) for a, v in zip(head.actuators, head.clamp(cand))}
            change = shoot(cand)
            dist, others = goal.distance(change)
            better = dist is not None and dist < best_dist - 1e-6
            if better or change is None:
                break
            u = fw.scale(np.array([cand[a] for a in acts]))       # where the head was sent (clamped)
            du = u - u_best
            if float(du @ du) > 1e-12:
                got = np.array([change.get(a, 0.0) for a in data.aus])[solver.cols]
                pred = fw.predict_scaled(u)[0][solver.cols] + bias + slope @ du
                slope = slope + np.outer(got - pred, du) / float(du @ du)
        if not better and change is not None and probe:
            cand, change, dist, others, better = _probe_round(goal, solver, head, best_pose, u_best, shown, bias,
                                                              best_dist, radius, shoot)
        ref.rounds.append(RefineRound(k, cand, change, dist, others, better))
        if better:
            best_pose, best_change, best_dist, ref.best = cand, change, dist, k
            if t < 1.0:
                radius *= t               # a step that had to be shortened: the model is off that far
        else:
            radius *= BACKTRACK[-1]
    if ref.best != 0 and verify_shots > 0:
        ref.verified = verify(goal, shoot, pose, best_pose, verify_shots)
        if ref.verified["returned"] == "computed":
            best_pose, ref.best = pose, 0
    return best_pose, ref


def _pose_at(u: np.ndarray, base: Mapping[str, float], fw: Any, head: Head) -> dict[str, float]:
    """Every actuator of ``head``: ``base`` with the learned ones at scaled ``u``, clamped."""
    cand = dict(base)
    cand.update({a: float(v) for a, v in zip(fw.actuators, fw.lo + u * (fw.hi - fw.lo))})
    return {a.name: float(v) for a, v in zip(head.actuators, head.clamp(cand))}


def _probe_round(goal: Goal, solver: Any, head: Head, best_pose: dict[str, float], u_best: np.ndarray,
                 shown: np.ndarray, bias: np.ndarray, best_dist: float, radius: float, shoot: Shoot):
    """When the model's steps did not help: measure the face's own gradient, one learned actuator
    moved at a time (each probe a pose shown through the safety stage), and step on that.  A probe
    moves by :data:`PROBE`, or by the round's trust box when that has shrunk below it; one that does
    not lower the distance is followed by the probe the other way, so a better pose one probe away
    along any actuator is found (a compass search, which a measured, quantised distance needs once
    the model's steps stop helping), and the gradient is then the central difference.  Returns
    ``(pose, change, distance, others, better)`` of the best candidate."""
    fw = solver.forward
    data = solver.data
    n = len(fw.actuators)
    size = min(PROBE, radius)
    measured = np.zeros((len(solver.cols), n))
    model = np.zeros_like(measured)
    f0 = fw.predict_scaled(u_best)[0][solver.cols]
    best: tuple | None = None
    last: tuple | None = None
    for j in range(n):
        first = 1.0 if u_best[j] + size <= 1.0 else -1.0
        seen: list[tuple[float, np.ndarray]] = []
        for sign in (first, -first):
            u = u_best.copy()
            u[j] = np.clip(u[j] + sign * size, 0.0, 1.0)
            cand = _pose_at(u, best_pose, fw, head)
            h = float(fw.scale(np.array([cand[a] for a in fw.actuators]))[j] - u_best[j])
            if abs(h) < 1e-6:
                continue
            change = shoot(cand)
            if change is None:
                continue
            dist, others = goal.distance(change)
            last = (cand, change, dist, others, False)
            seen.append((h, np.array([change.get(a, 0.0) for a in data.aus])[solver.cols]))
            if dist is not None and dist < best_dist - 1e-6:
                if best is None or dist < best[2]:
                    best = (cand, change, dist, others, True)
                break                     # this direction helps: no need to look the other way
        if not seen:
            continue
        # the face's and the model's slope along actuator j, from the same points
        (h1, g1), (h2, g2) = seen if len(seen) == 2 else (seen[0], (0.0, shown))
        e = np.eye(n)[j]
        m1 = fw.predict_scaled(u_best + h1 * e)[0][solver.cols]
        m2 = fw.predict_scaled(u_best + h2 * e)[0][solver.cols] if h2 else f0
        measured[:, j] = (g1 - g2) / (h1 - h2)
        model[:, j] = (m1 - m2) / (h1 - h2)
    # the step on the measured gradient: the model plus bias, its slope replaced by the face's
    u = goal.step(u_best, bias, radius, measured - model)
    cand = _pose_at(u, best_pose, fw, head)
    change = shoot(cand)
    dist, others = goal.distance(change)
    if dist is not None and dist < best_dist - 1e-6 and (best is None or dist < best[2]):
        best = (cand, change, dist, others, True)
    if best is not None:
        return best
    return (cand, change, dist, others, False) if change is not None or last is None else last


class HeadCamera:
    """Shows poses on a head through its transport (the safety stage: ramped, clamped) and films
    them with the head's camera; the neutral frame is taken first and measured against."""

    def __init__(self, head: Head, extractor: str, reg: Any, port: str | None = None,
                 camera: str | None = None, settle: float | None = None):
        from faceapp.hardware.readback import ramp_start
        from faceapp.hardware.rig import default_camera, open_camera, open_transport
        from faceapp.live.emotions import RENDER_SETTLE, can_render

        self.head, self.extractor, self.reg = head, extractor, reg
        spec = camera or default_camera(head)
        if camera is None and can_render(head):     # the deterministic render of the measure
            spec = spec + ("," if ":" in spec else ":") + "noise=0,flicker=0"
        self.settle = max(head.settle, RENDER_SETTLE) if settle is None else float(settle)
        self.transport = open_transport(head, port=port, reg=reg)
        try:
            self.camera = open_camera(spec, head, self.transport, reg=reg)
        except BaseException:
            self.transport.close()
            raise
        ramp_start(self.transport)
        self.neutral_frame = self.frame({a.name: a.neutral for a in head.actuators})

    def frame(self, values: Mapping[str, float]) -> Any:
        t = self.transport
        t.send(dict(values))
        if not t.wait_settled():
            raise UserError(f"{t.describe()}: the pose was not reached (the head's safety rules keep it from there)")
        t.clock.sleep(self.settle)
        self.camera.flush()
        frame = self.camera.read()
        if frame is None:
            raise UserError("the head's camera gave no frame")
        return frame

    def __call__(self, values: Mapping[str, float]) -> dict[str, float] | None:
        from faceapp.live.emotions import measure_change

        return measure_change(self.neutral_frame, self.frame(values), self.extractor, self.reg)

    def close(self) -> None:
        try:
            self.transport.ease_to_neutral()
            self.transport.wait_settled()
        finally:
            try:
                self.camera.close()
            finally:
                self.transport.close()

    def __enter__(self) -> "HeadCamera":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def check_refine(rounds: Any, intensity: float = 1.0) -> int:
    """The number of rounds, checked: a whole number in 0..:data:`MAX_ROUNDS`, on full expressions
    only (the goal is the full expression's AU pattern; a partial one has none)."""
    if isinstance(rounds, bool) or not isinstance(rounds, int) or not 0 <= rounds <= MAX_ROUNDS:
        raise UserError(f"--refine takes a whole number of rounds in 0..{MAX_ROUNDS}, got {rounds!r}")
    if rounds and intensity != 1.0:
        raise UserError(f"--refine works on full expressions (--intensity 1), got --intensity {intensity:g}: "
                        "the goal of a partial expression is not an AU pattern")
    return rounds


def refine_run(run: Any, rounds: int, extractor: str = "dlib68", reg: Any = None,
               table: ExpressionTable | None = None, port: str | None = None,
               names: Sequence[str] | None = None, shoot: Shoot | None = None) -> Any:
    """Refine every result of an :class:`~faceapp.live.emotions.ExpressionRun` in place: its
    ``values`` become the best pose found, its ``refine`` the rounds.  Full intensity only (the
    goal is the full expression's AU pattern)."""
    from faceapp.live.expression_methods import SolveMethod

    for r in run.results:
        check_refine(rounds, r.intensity)
    if reg is None:
        from faceapp.plugins import registries

        reg = registries()
    solver = run.solver if isinstance(getattr(run, "solver", None), SolveMethod) else SolveMethod(run.data)
    table = table or load_table()
    cam = None if shoot is not None else HeadCamera(run.head, extractor, reg, port=port)
    try:
        for r in run.results:
            if names is not None and r.name not in names:
                continue
            best, ref = refine_one(table.resolve(r.name), solver, run.head, r.values, rounds, shoot or cam)
            r.values = best
            r.refine = ref.to_dict()
    finally:
        if cam is not None:
            cam.close()
    return run


def refine_pose(solver: Any, blend: Blend, head: Head, values: Mapping[str, float], rounds: int,
                extractor: str, reg: Any = None, port: str | None = None,
                shoot: Shoot | None = None) -> tuple[dict[str, float], dict[str, Any]]:
    """One expression's pose refined on ``head`` (the Emotions page's Refine): ``values`` (the
    learned actuators or all of them; the rest at neutral) filmed through the head's camera for
    ``rounds`` rounds; returns the best pose (every actuator) and the rounds as in the JSON."""
    from faceapp.live.expression_methods import SolveMethod

    check_refine(rounds)
    if reg is None:
        from faceapp.plugins import registries

        reg = registries()
    solve = solver if isinstance(solver, SolveMethod) else SolveMethod(solver.data)
    pose = {a.name: float(a.neutral) for a in head.actuators}
    pose.update({k: float(v) for k, v in values.items() if k in pose})
    cam = None if shoot is not None else HeadCamera(head, extractor, reg, port=port)
    try:
        best, ref = refine_one(blend, solve, head, pose, rounds, shoot or cam)
    finally:
        if cam is not None:
            cam.close()
    return best, ref.to_dict()

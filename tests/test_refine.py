"""Closed-loop refinement (issue 21, item 4) on the simulated head, on its virtual clock.

The forward model here is deliberately wrong (the simulator's own AU map, every AU under- or
over-predicted by a fixed factor, as a fitted model is off by its fitting error), and the head is
watched through its ground truth (the AUs the simulated muscles make), so the test looks at the
loop itself: every pose goes through the sim transport's safety stage, and the distance between the
shown and the target AUs never rises, falls over the rounds on every emotion with reachable AUs,
and falls from round to round on at least five of the six (one may reach the optimum early)."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.data.observation import AU_NAMES
from faceapp.learn.correlation_stats import analyze_arrays
from faceapp.learn.forward import AuData, ForwardModel
from faceapp.live.expression_methods import SolveMethod, reachable
from faceapp.live.expressions import load_table
from faceapp.live.refine import Goal, check_refine, refine_one
from faceapp.util.errors import UserError
from faceapp_head_sim import simulated_head
from faceapp_head_sim.transport import open_sim

EMOTIONS = ("anger", "disgust", "fear", "happy", "sadness", "surprise")


class Biased:
    """The simulator's true AUs of a pose, each AU scaled by a fixed wrong factor."""

    def __init__(self, world, head, acts):
        self.world, self.head, self.acts = world, head, acts
        self.index = [head.names.index(a) for a in acts]
        rng = np.random.default_rng(7)
        self.factor = rng.uniform(0.55, 1.6, len(AU_NAMES))
        self.lo = np.array([head.actuator(a).min for a in acts], float)
        self.hi = np.array([head.actuator(a).max for a in acts], float)

    def truth(self, values: np.ndarray) -> np.ndarray:
        full = np.tile(self.head.neutral.astype(float), (len(values), 1))
        full[:, self.index] = values
        ch = self.world.actuators.respond(full) @ self.world.drive
        return self.world.au_intensities(ch)

    def predict(self, u: np.ndarray) -> np.ndarray:
        u = np.atleast_2d(u)
        return self.truth(self.lo + u * (self.hi - self.lo)) * self.factor


@pytest.fixture(scope="module")
def rig():
    head = simulated_head()
    acts = list(head.learned_names)
    transport = open_sim(head, seed=3)
    model = Biased(transport.world, head, acts)
    rng = np.random.default_rng(0)
    U = rng.uniform(0.0, 1.0, (160, len(acts)))
    Y = model.lo + U * (model.hi - model.lo)
    A = model.truth(Y)
    data = AuData(Y, A, acts, list(AU_NAMES), head, analyze_arrays(Y, A, acts, list(AU_NAMES)))
    solver = SolveMethod(data, forward=ForwardModel(acts, list(AU_NAMES), model.lo, model.hi, model, {}))
    yield head, transport, solver
    transport.close()


class Shoot:
    """Show a pose through the transport (safety stage), settle on the virtual clock, read the
    AUs the head shows against its neutral."""

    def __init__(self, head, transport):
        self.head, self.t = head, transport
        self.sent: list[dict[str, float]] = []
        self.base = self._aus({a.name: a.neutral for a in head.actuators})

    def _aus(self, values) -> np.ndarray:
        self.t.send(dict(values))
        assert self.t.wait_settled()
        self.t.clock.sleep(self.head.settle)
        return self.t.observe().aus

    def __call__(self, values):
        self.sent.append(dict(values))
        shown = self._aus(values)
        return {a: float(v) for a, v in zip(AU_NAMES, shown - self.base)}


def test_distance_falls_every_round_on_every_reachable_emotion(rig):
    head, transport, solver = rig
    table = load_table(include_user=False)
    shoot = Shoot(head, transport)
    done = strict = verified = 0
    for name in EMOTIONS:
        blend = table.resolve(name)
        if not reachable(blend, solver.data):
            continue
        values = {a.name: float(a.neutral) for a in head.actuators}
        values.update(solver.full_values(blend))
        before = len(shoot.sent)
        best, ref = refine_one(blend, solver, head, values, 3, shoot)
        d = ref.distances
        assert len(d) == 4 and None not in d, (name, d)
        assert all(b <= a for a, b in zip(d, d[1:])), (name, d)     # the kept pose never gets worse
        assert d[-1] < d[0] - 1e-4, (name, d)                          # and refinement helped
        strict += all(b < a for a, b in zip(d, d[1:]))                 # falls round to round
        assert best == ref.rounds[ref.best].values
        # fresh readings of the computed and the kept pose after the rounds (here: the true AUs)
        assert ref.verified is not None and ref.verified["shots"] == 3
        verified += ref.verified["returned"] == "refined"
        # every candidate was shown, and within every actuator's range (the transport clamps too)
        assert len(shoot.sent) - before >= 4
        for pose in shoot.sent[before:]:
            for a in head.actuators:
                assert a.min <= pose[a.name] <= a.max
        done += 1
    assert done >= 5
    # some emotions reach the head's optimum within the rounds (disgust's one reachable AU, AU09,
    # only comes through the mouth corners' coupling): there no step lowers the distance further
    assert strict >= 5, (strict, done)
    assert verified == done                        # and the refined poses read better when shown again
    # every pose reached the simulated muscles through the transport (its safety stage ramps a
    # jump into several commands): the world saw at least one command per pose shown
    assert transport.world.commands >= len(shoot.sent) + 1


def test_round_dict_keeps_the_shape(rig):
    head, transport, solver = rig
    blend = load_table(include_user=False).resolve("happy")
    values = {a.name: float(a.neutral) for a in head.actuators}
    values.update(solver.full_values(blend))
    _, ref = refine_one(blend, solver, head, values, 2, Shoot(head, transport))
    out = ref.to_dict()
    assert [r["round"] for r in out["rounds"]] == [0, 1, 2]
    assert out["distances"][0] >= out["distances"][-1]
    assert set(out["rounds"][0]["values"]) == set(head.names)


@pytest.mark.parametrize("bad", [-1, 21, 1.5, True, "3"])
def test_refine_rounds_are_checked(bad):
    with pytest.raises(UserError, match="--refine"):
        check_refine(bad)


def test_refine_needs_full_intensity():
    with pytest.raises(UserError, match="intensity"):
        check_refine(3, intensity=0.5)
    assert check_refine(0, intensity=0.5) == 0


def test_probe_round_looks_the_other_way(rig):
    """Once the model's steps stop helping, each learned actuator is probed, and the other way when
    the first way does not help (a compass search): a better pose only below the best one, along
    one actuator, is found and kept.  Probing one way only, it was missed."""
    from faceapp.live.refine import _probe_round

    head, transport, solver = rig
    goal = Goal(load_table(include_user=False).resolve("happy"), solver)
    fw = solver.forward
    acts = list(fw.actuators)
    j = acts.index("mouth_corner_up")
    u_best = np.full(len(acts), 0.5)
    best_pose = {a.name: float(a.neutral) for a in head.actuators}
    best_pose.update({a: float(v) for a, v in zip(acts, fw.lo + u_best * (fw.hi - fw.lo))})
    aus = [solver.data.aus[c] for c in solver.cols]
    far = {a: float(lo) for a, lo in zip(aus, solver.lo)}                 # every moved AU at rest
    near = {a: float(lo + span * g) for a, lo, span, g in zip(aus, solver.lo, solver.span, goal.goal)}
    shown_poses = []

    def shoot(values):
        u = fw.scale(np.array([values[a] for a in acts]))
        shown_poses.append(u)
        others_still = np.abs(np.delete(u - u_best, j)).max() < 1e-3
        return dict(near if others_still and -0.1 < u[j] - 0.5 < -0.01 else far)

    best_dist = goal.distance(far)[0]
    shown = np.array([far[a] for a in aus])
    pose, change, dist, _, better = _probe_round(goal, solver, head, best_pose, u_best, shown,
                                                 np.zeros(len(aus)), best_dist, 0.25, shoot)
    assert better and dist < best_dist - 0.1
    assert pose["mouth_corner_up"] < best_pose["mouth_corner_up"]
    assert change == near
    for a in head.actuators:                           # every probe within the actuator's range
        assert a.min <= pose[a.name] <= a.max


def test_a_kept_pose_that_reads_worse_when_shown_again_is_not_returned(rig):
    """The winner's curse: a candidate read once as better than the computed pose is kept by the
    rounds, but fresh readings after them show it worse; the computed pose is returned."""
    head, _, solver = rig
    blend = load_table(include_user=False).resolve("happy")
    goal = Goal(blend, solver)
    aus = [solver.data.aus[c] for c in solver.cols]

    def reading(frac: float) -> dict[str, float]:
        """Every target AU ``frac`` of the way to its goal, the others at rest."""
        return {a: float(lo + span * g * frac) for a, lo, span, g in zip(aus, solver.lo, solver.span, goal.goal)}

    computed = {a.name: float(a.neutral) for a in head.actuators}
    computed.update(solver.full_values(blend))
    calls = {"computed": 0, "other": 0}

    def shoot(values):
        same = all(abs(values[k] - computed[k]) < 1e-9 for k in computed)
        key = "computed" if same else "other"
        calls[key] += 1
        if key == "computed":
            return reading(0.5 if calls[key] == 1 else 0.8)     # round 0 mid, later readings good
        return reading(1.0 if calls[key] == 1 else 0.2)         # one lucky reading, then bad

    best, ref = refine_one(blend, solver, head, computed, 1, shoot, probe=False)
    assert ref.rounds[1].kept and ref.distances[1] < ref.distances[0]      # the round kept it
    assert ref.verified["returned"] == "computed" and ref.verified["computed"] < ref.verified["refined"]
    assert best == computed and ref.best == 0
    assert ref.to_dict()["verified"]["shots"] == 3

"""The alignment stages on their own (issue 13): MinMax's shared gain and the chains of stages.

These drive :mod:`faceapp.live.alignment` with the simulator's ground-truth neutral face and
synthetic feature vectors, so each test sees exactly what a stage does; the loop-level tests (every
alignment on the virtual clock with a simulated person) are in ``test_mirror.py``.
"""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.data.observation import AU_NAMES
from faceapp.features import kinds
from faceapp.hardware.rig import resolve_head
from faceapp.learn.neutral import eye_centre_distance
from faceapp.live.alignment import Alignment, Context, MinMax, NeutralFace
from faceapp.util.clock import VirtualClock


@pytest.fixture(scope="module")
def robot_neutral() -> NeutralFace:
    from faceapp_head_sim.world import SimWorld

    head = resolve_head("simulated")
    world = SimWorld(head, clock=VirtualClock(), seed=0)
    world.command(head.neutral)
    world.clock.sleep(2.0)
    truth = world.truth()
    front = kinds.frontal_landmarks(truth.landmarks_3d, truth.pose_r)[0]
    return NeutralFace(front, np.full(len(AU_NAMES), np.nan), np.zeros(3), eye_centre_distance(front), 1)


def _minmax(h_neutral: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> MinMax:
    """A MinMax stage whose features are given vectors (no robot neutral: anchored mid-range)."""
    human = NeutralFace(np.zeros((68, 3)), np.full(len(AU_NAMES), np.nan), np.zeros(3), 1.0, 1)
    st = MinMax()
    st.start(Context(features=lambda obs: h_neutral, robot=None, human=human, ranges=(lo, hi), lengths=False))
    return st


def test_minmax_learns_a_larger_amplitude_as_one_gain():
    """A person who moves every feature 1.3x as far as the robot: once the range has been seen,
    the shared gain is about 1.3 and the aligned features are the robot's equivalents."""
    rng = np.random.default_rng(3)
    n = 200
    lo, hi = np.zeros(n), rng.uniform(1.0, 3.0, n)
    mid = (lo + hi) / 2
    h_neutral = mid + rng.normal(0, 0.2, n)          # another face: other neutral values
    st = _minmax(h_neutral, lo, hi)
    robot = [lo + (hi - lo) * rng.uniform(0, 1, n) for _ in range(80)]
    out = None
    for r in robot:
        x = h_neutral + 1.3 * (r - mid)
        st.features(x)
        out = st.features(x)                         # two frames in a row: the extreme counts
    assert st.gain == pytest.approx(1.3, abs=0.06)
    r = robot[-1]
    assert np.median(np.abs(out - r) / (hi - lo)) < 0.05
    # and a person who moves like the robot keeps gain 1
    same = _minmax(h_neutral, lo, hi)
    for r in robot[:40]:
        same.features(h_neutral + 0.9 * (r - mid))
        same.features(h_neutral + 0.9 * (r - mid))
    assert same.gain == 1.0


def test_minmax_gain_is_capped_and_ignores_a_one_frame_glitch():
    n = 50
    lo, hi = np.zeros(n), np.ones(n)
    st = _minmax(np.full(n, 0.5), lo, hi)
    st.features(np.full(n, 0.5))
    st.features(np.full(n, 9.0))                     # one frame far out: not an extreme yet
    assert st.gain == 1.0
    st.features(np.full(n, 9.0))
    assert st.gain == MinMax.gain_max                # a person cannot be read as 17x the robot


def test_the_robot_neutral_is_not_aligned_like_the_human(robot_neutral):
    """In ``displacement+minmax`` the human's neutral goes through the displacement (and so becomes the
    robot's neutral) but the robot's own does not: the size ratio MinMax sees is exactly 1."""
    human = NeutralFace(robot_neutral.landmarks * 1.25, robot_neutral.aus, np.zeros(3), robot_neutral.iod * 1.25, 10)
    feats = lambda obs: kinds.build("distances", obs)[0]  # noqa: E731
    r_neutral = feats(robot_neutral.observation())
    ranges = (r_neutral * 0.9, r_neutral * 1.1)
    chain = Alignment("displacement+minmax")
    chain.start(Context(feats, robot_neutral, human, ranges, lengths=True))
    mm = chain.stages[-1]
    assert mm.k == pytest.approx(1.0)
    # the human's neutral maps onto the robot's neutral features
    obs = human.observation()
    np.testing.assert_allclose(chain.features(feats(chain.observation(obs))), r_neutral, rtol=1e-6)
    # minmax alone scales the prior by the face sizes instead
    alone = Alignment("minmax")
    alone.start(Context(feats, robot_neutral, human, ranges, lengths=True))
    assert alone.stages[0].k == pytest.approx(1.25)
    np.testing.assert_allclose(alone.features(feats(obs)), r_neutral, rtol=1e-6)


def test_procrustes_undoes_size_rotation_and_place(robot_neutral):
    """A face that is the robot's, larger, turned and moved, is put back onto the robot's neutral."""
    from faceapp.features.facemodel import euler_to_matrix

    rot = euler_to_matrix(np.array([[0.1, -0.2, 0.05]]))[0]
    moved = robot_neutral.landmarks @ rot.T * 1.3 + np.array([5.0, -3.0, 400.0])
    human = NeutralFace(robot_neutral.landmarks, robot_neutral.aus, np.zeros(3), robot_neutral.iod, 1)
    chain = Alignment("procrustes")
    chain.start(Context(lambda o: np.zeros(1), robot_neutral, human, None))
    obs = human.observation()
    obs.landmarks_3d = moved
    out = chain.observation(obs).landmarks_3d
    np.testing.assert_allclose(out - out.mean(axis=0), robot_neutral.landmarks - robot_neutral.landmarks.mean(axis=0),
                               atol=1e-6)

"""dlib68 follows a wide-open jaw on a face with a longer lower face than the robot's (issue 13).

The shape predictor only reaches so far below the box it is given: on simulated person identity 1
(nose-chin 1.12x the robot's) with the jaw wide open, a single prediction in the tracked box puts the
chin 16-19 px above the truth.  The extractor then predicts again (up to 3 times) in a box stretched to
the chin (``faceapp_dlib.extractor.CHIN_REACH``).  The longer-face tests fail without it; the
robot-face one guards what already worked.
"""
from __future__ import annotations

import math

import numpy as np
import pytest

import faceapp_head_sim.person as person
from faceapp.plugins import registries
from faceapp.util.clock import VirtualClock
from faceapp_dlib import extractor


@pytest.fixture(scope="module")
def head():
    return registries().heads.get("simulated")


def _chin_error(head, identity: int, jaw: float, lips: float) -> tuple[float, float]:
    """Mean (dlib chin y - true chin y, mean |2D error| of all 68 points) over the last frames of a
    held pose, after 15 neutral frames to start tracking.  Deterministic: seeded, virtual clock."""
    src = person.SimPerson(head, VirtualClock(), identity=identity, seed=0, neck=0.0)
    src._next_pose = math.inf       # no random poses: the test commands its own
    ex = registries().extractors.get("dlib68").create()
    for _ in range(15):
        assert ex.extract(src.read()).success
    pose = head.neutral.astype(float).copy()
    pose[head.index("jaw_down")] = jaw
    pose[head.index("lips_open")] = lips
    src.world.command(pose)
    chin, mean = [], []
    for i in range(24):
        frame = src.read()
        obs = ex.extract(frame)
        assert obs.success
        if i >= 16:                 # settled
            truth = frame.truth.landmarks_2d
            chin.append(obs.landmarks_2d[8, 1] - truth[8, 1])
            mean.append(np.linalg.norm(obs.landmarks_2d - truth, axis=1).mean())
    return float(np.mean(chin)), float(np.mean(mean))


@pytest.mark.parametrize("lips", [0.0, 255.0])
def test_wide_open_jaw_of_a_longer_face(head, lips, monkeypatch):
    """The chin within 6 px of the truth (one prediction: 16-19 px short), and the 68 points on the
    whole closer to it than with one prediction (with HOG alone 3.6 / 4.6 px against 4.5 / 5.7; with
    BlazeFace finding the face, whose first box differs a little, 3.7 against 4.2 with the lips closed)."""
    chin, mean = _chin_error(head, 1, 255.0, lips)
    monkeypatch.setattr(extractor, "CHIN_PASSES", 0)      # the predictor once, in the tracked box
    chin_once, mean_once = _chin_error(head, 1, 255.0, lips)
    assert chin_once < -12.0, chin_once                     # the failure this fixes is still there
    assert abs(chin) <= 6.0, (chin, chin_once)
    assert mean < mean_once - 0.3, (mean, mean_once)


def test_robots_own_face_still_followed(head):
    """The robot's own widest jaw and its neutral face: the chin stays within 2 px of the truth."""
    for jaw, lips in ((255.0, 255.0), (0.0, 0.0)):
        chin, mean = _chin_error(head, 0, jaw, lips)
        assert abs(chin) <= 2.0, (jaw, chin)
        assert mean <= 3.5, (jaw, mean)

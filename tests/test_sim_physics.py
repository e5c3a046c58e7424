"""Physics of the simulated head: lag, backlash, saturation, couplings, seeds (virtual time only)."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.util.clock import VirtualClock
from faceapp.plugins import registries
from faceapp_head_sim.params import CHANNELS
from faceapp_head_sim.physics import ActuatorBank
from faceapp_head_sim.world import SimWorld


@pytest.fixture
def head():
    return registries().heads.get("simulated")


def _world(head, seed=0):
    return SimWorld(head, clock=VirtualClock(), seed=seed)


def _pose(head, **values):
    return head.vector(values)


def test_first_order_lag_partway_at_50ms_nearly_there_at_250ms(head):
    w = _world(head)
    j = head.index("jaw_down")
    start = w.positions()[j]
    w.command(_pose(head, jaw_down=255))
    target = w.actuators._segments[-1].target[j]
    w.clock.sleep(0.05)
    early = (w.positions()[j] - start) / (target - start)
    w.clock.sleep(0.20)
    late = (w.positions()[j] - start) / (target - start)
    assert 0.2 < early < 0.7, early
    assert late > 0.85, late
    # the face follows: the chin is partway down at 0.05 s and nearly down at 0.25 s
    w2 = _world(head)
    chin0 = w2.truth().landmarks_2d[8, 1]
    w2.command(_pose(head, jaw_down=255))
    w2.clock.sleep(0.05)
    chin_early = w2.truth().landmarks_2d[8, 1]
    w2.clock.sleep(0.20)
    chin_late = w2.truth().landmarks_2d[8, 1]
    w2.clock.sleep(2.0)
    chin_end = w2.truth().landmarks_2d[8, 1]
    assert chin_end - chin0 > 20
    assert 0.1 < (chin_early - chin0) / (chin_end - chin0) < 0.75
    assert (chin_late - chin0) / (chin_end - chin0) > 0.85


def test_state_does_not_depend_on_how_often_it_is_looked_at(head):
    a, b = _world(head, seed=3), _world(head, seed=3)
    poses = [_pose(head, jaw_down=200, lips_open=90), _pose(head, mouth_corner_up=255, nod=30)]
    for pose in poses:
        a.command(pose)
        b.command(pose)
        for _ in range(40):          # a is sampled at 400 Hz, b not at all
            a.clock.sleep(0.0025)
            a.channels()
        b.clock.sleep(0.1)
    assert a.clock.now() == pytest.approx(b.clock.now(), abs=1e-12)
    np.testing.assert_allclose(a.positions(), b.positions(), rtol=1e-12, atol=1e-9)
    np.testing.assert_allclose(a.channels(), b.channels(), rtol=1e-12, atol=1e-12)


def test_seed_reproduces_and_changes_the_noise(head):
    def run(seed):
        w = _world(head, seed)
        for v in (40, 200, 120):
            w.command(_pose(head, eyebrow_up=v, lip_shrink=255 - v))
            w.clock.sleep(0.3)
        return w.positions()

    np.testing.assert_array_equal(run(5), run(5))
    assert np.abs(run(5) - run(6)).max() > 0.1


def test_backlash_depends_on_the_direction_of_approach(head):
    w = _world(head)
    j = head.index("mouth_corner_up")
    w.command(_pose(head, mouth_corner_up=0))
    w.clock.sleep(1.0)
    w.command(_pose(head, mouth_corner_up=128))   # from below
    w.clock.sleep(1.0)
    from_below = w.actuators._segments[-1].target[j]
    w.command(_pose(head, mouth_corner_up=255))
    w.clock.sleep(1.0)
    w.command(_pose(head, mouth_corner_up=128))   # from above
    w.clock.sleep(1.0)
    from_above = w.actuators._segments[-1].target[j]
    band = w.actuators.backlash[j]
    # repeatability noise (sd 2) is drawn per command; the band (6) dominates
    assert from_above - from_below > band / 3


def test_response_is_soft_and_saturates(head):
    bank = ActuatorBank(head)
    j = head.index("jaw_down")
    x = np.tile(head.neutral, (256, 1))
    x[:, j] = np.arange(256)
    r = np.array([bank.respond(row)[j] for row in x])
    assert r[0] == pytest.approx(0.0, abs=1e-9) and r[255] == pytest.approx(1.0, abs=1e-9)
    assert (np.diff(r) > 0).all()
    slope = np.diff(r)
    assert slope[:20].mean() < 0.6 * slope[118:138].mean()
    assert slope[-20:].mean() < 0.6 * slope[118:138].mean()
    # centred actuators (neck) respond in [-1, 1] around their neutral
    k = head.index("nod")
    x[:, k] = np.arange(256)
    r = np.array([bank.respond(row)[k] for row in x])
    assert r[0] == pytest.approx(-1.0) and r[255] == pytest.approx(1.0) and abs(r[128]) < 1e-9


def _settled_channels(head, **values):
    w = _world(head)
    w.command(_pose(head, **values))
    w.clock.sleep(2.0)
    return dict(zip(CHANNELS, w.channels())), w.truth().landmarks_2d


def test_couplings_reported_for_the_real_head(head):
    base, lm0 = _settled_channels(head)
    smile, lm_smile = _settled_channels(head, mouth_corner_up=255)
    # actuator 7 also raises the cheeks, narrows the eyes and wrinkles the nose (AU6, AU7, AU9)
    for ch in ("cheek_raise", "lid_lower", "nose_wrinkle"):
        assert smile[ch] > base[ch] + 0.2, ch
    lower_lids = [40, 41, 46, 47]
    assert (lm_smile[lower_lids, 1] < lm0[lower_lids, 1] - 1.0).all()     # eyes narrow from below
    assert (lm_smile[[31, 35], 1] < lm0[[31, 35], 1] - 1.5).all()         # nostrils pulled up
    # actuator 1 also pulls the brows and touches the lips (AU1/2, AU23/25)
    lids, lm_lids = _settled_channels(head, upper_eyelid_down=255)
    assert lids["brow_pull"] > 0.3 and lids["lip_purse"] > 0.05 and lids["lip_part"] > 0.05
    assert (lm_lids[17:27, 1] - lm0[17:27, 1]).mean() > 2.0


def test_unknown_actuators_move_nothing(head):
    from faceapp.hardware.head import parse_head

    other = parse_head("""
[head]
name = "custom"
[transport]
kind = "sim"
[[actuators]]
name = "ear_wiggle"
channel = 0
min = 0
max = 100
neutral = 0
""")
    from faceapp_head_sim.face import load_face

    w = _world(other)
    w.command(np.array([100.0]))
    w.clock.sleep(1.0)
    assert np.all(w.channels() == 0)
    np.testing.assert_allclose(w.truth().landmarks_2d, load_face().landmarks, atol=1e-6)

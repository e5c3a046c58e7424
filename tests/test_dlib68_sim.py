"""dlib68 on frames of the simulated head, against the simulator's ground truth."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.data.observation import AU_NAMES
from faceapp.plugins import registries
from faceapp_dlib.accuracy import measure, random_poses


@pytest.mark.slow
def test_acceptance_200_random_poses():
    """Issue 4: face found in >= 98 % of 200 random poses, mean 2D error <= 3 % of the inter-ocular
    distance.  The same figures: ``python -m faceapp_dlib.accuracy``."""
    acc = measure(poses=200, seed=0)
    print("\n".join(acc.lines()))
    assert acc.detection_rate >= 0.98
    assert acc.mean_error_iod <= 0.03


def test_random_poses_move_only_learned_actuators():
    head = registries().heads.get("simulated")
    p = random_poses(head, 50, seed=4)
    learned = [head.index(a.name) for a in head.learned]
    fixed = [i for i in range(len(head.actuators)) if i not in learned]
    assert (p[:, fixed] == head.neutral[fixed]).all()
    assert (p[:, learned].std(axis=0) > 30).all()
    np.testing.assert_array_equal(p, random_poses(head, 50, seed=4))


def test_au_estimates_follow_the_actuators():
    reg = registries()
    head = reg.heads.get("simulated")
    tr = reg.transports.get("sim").open(head)
    cam = reg.frame_sources.get("sim").open("sim", head=head, transport=tr)
    ex = reg.extractors.get("dlib68").create()

    def aus(values) -> np.ndarray:
        tr.send_now(values)
        tr.clock.sleep(head.settle)
        cam.flush()
        obs = ex.extract(cam.read())
        assert obs.success
        return obs.aus

    rest = np.array([aus(head.neutral) for _ in range(10)])
    top = rest.max(axis=0)

    def moved(actuator: str) -> np.ndarray:
        v = head.neutral.astype(float).copy()
        v[head.index(actuator)] = head.actuator(actuator).max
        return aus(v)

    au = AU_NAMES.index
    assert moved("jaw_down")[au("AU26")] > top[au("AU26")] + 1.5
    assert moved("eyebrow_up")[au("AU02")] > top[au("AU02")] + 1.0
    assert moved("upper_eyelid_down")[au("AU45")] > top[au("AU45")] + 1.0
    assert moved("lower_eyelid_up")[au("AU06")] > top[au("AU06")] + 0.5

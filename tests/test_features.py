"""Feature vectors: AUs, frontal landmarks, pairwise distances, hold averages."""
from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.distance import pdist

from faceapp.features import kinds as F
from faceapp.util.errors import UserError
from faceapp.features.facemodel import MODEL_MM, euler_to_matrix
from faceapp.data.featurefile import FeatureTable, parse_features, read_features
from faceapp.data.observation import Observation


def _posed(rng: np.random.Generator, shape: np.ndarray | None = None) -> tuple[Observation, np.ndarray]:
    """An observation of ``shape`` (head coordinates) seen under a random pose, and that shape."""
    shape = MODEL_MM + rng.normal(0, 2, (68, 3)) if shape is None else shape
    r = rng.uniform(-0.5, 0.5, 3)
    t = rng.uniform([-100, -100, 300], [100, 100, 900])
    cam = shape @ euler_to_matrix(r).T + t
    return Observation(success=True, confidence=1.0, landmarks_2d=cam[:, :2], landmarks_3d=cam, pose_t=t,
                       pose_r=r, aus=rng.uniform(0, 5, 17)), shape


def test_kinds_and_sizes():
    assert list(F.FEATURE_KINDS) == ["aus", "landmarks", "distances"]
    assert {k: v.dim for k, v in F.FEATURE_KINDS.items()} == {"aus": 17, "landmarks": 204, "distances": 2278}
    assert F.feature_names("aus")[0] == "AU01_r"
    assert F.feature_names("landmarks")[:2] == ["X_0", "X_1"] and F.feature_names("landmarks")[68] == "Y_0"
    assert F.feature_names("distances")[:2] == ["d_0_1", "d_0_2"] and F.feature_names("distances")[-1] == "d_66_67"
    with pytest.raises(UserError, match="unknown feature kind 'pixels'; known: aus, landmarks, distances"):
        F.build("pixels", [])


def test_landmarks_are_centred_and_rotated_back_to_frontal(rng):
    obs, shape = _posed(rng)
    v = F.build("landmarks", [obs])[0]
    frontal = v.reshape(3, 68).T  # OpenFace column order: X_0..X_67, Y_0.., Z_0..
    np.testing.assert_allclose(frontal, shape - shape.mean(axis=0), atol=1e-9)


def test_landmarks_do_not_depend_on_pose(rng):
    shape = MODEL_MM + rng.normal(0, 3, (68, 3))
    a, _ = _posed(rng, shape)
    b, _ = _posed(rng, shape)
    assert not np.allclose(a.landmarks_3d, b.landmarks_3d)
    np.testing.assert_allclose(F.build("landmarks", [a]), F.build("landmarks", [b]), atol=1e-9)


def test_distances_are_all_pairs_in_pdist_order(rng):
    obs = [_posed(rng)[0] for _ in range(3)]
    d = F.build("distances", obs)
    assert d.shape == (3, 2278)
    for o, row in zip(obs, d):
        np.testing.assert_allclose(row, pdist(o.landmarks_3d), rtol=1e-12)
    lm = obs[0].landmarks_3d
    assert d[0, 0] == pytest.approx(np.linalg.norm(lm[0] - lm[1]))
    assert d[0, -1] == pytest.approx(np.linalg.norm(lm[66] - lm[67]))
    # One observation on its own gives the same row as in a batch.
    np.testing.assert_allclose(F.build("distances", obs[1]), d[1:2], rtol=1e-12)


def test_failed_frames_are_nan_rows(rng):
    obs = [_posed(rng)[0], Observation.failed(frame=1), _posed(rng)[0]]
    for kind in F.FEATURE_KINDS:
        x = F.build(kind, obs)
        assert np.isfinite(x[[0, 2]]).all() and np.isnan(x[1]).all(), kind


def test_aus_are_copied(rng):
    obs = [_posed(rng)[0] for _ in range(2)]
    x = F.build("aus", obs)
    np.testing.assert_array_equal(x, np.stack([o.aus for o in obs]))


def test_table_and_observations_give_the_same_features(rng, tmp_path):
    obs = [_posed(rng)[0] for _ in range(4)] + [Observation.failed()]
    table = FeatureTable.from_observations(obs)
    for kind in F.FEATURE_KINDS:
        np.testing.assert_array_equal(F.build(kind, table), F.build(kind, obs))


def test_missing_columns_are_named():
    table = parse_features("frame, success, pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry, pose_Rz\n"
                           "1, 1, 0, 0, 500, 0, 0, 0\n", "pose_only.csv")
    with pytest.raises(UserError) as exc:
        F.build("distances", table)
    assert "pose_only.csv" in str(exc.value) and "X_0..X_67" in str(exc.value)
    assert "'distances'" in str(exc.value)


def test_hold_average_skips_frames_without_a_face():
    x = np.array([[1.0, 2.0], [3.0, 4.0], [np.nan, np.nan], [10.0, 10.0], [np.nan, np.nan]])
    means, counts = F.hold_average(x, [[0, 1, 2], [3], [4]])
    np.testing.assert_array_equal(means[0], [2.0, 3.0])
    np.testing.assert_array_equal(means[1], [10.0, 10.0])
    assert np.isnan(means[2]).all()
    np.testing.assert_array_equal(counts, [2, 1, 0])


def test_holds_from_labels_keeps_recording_order():
    labels, rows = F.holds_from_labels([5, 5, 2, 2, 2, 9])
    np.testing.assert_array_equal(labels, [5, 2, 9])
    assert [r.tolist() for r in rows] == [[0, 1], [2, 3, 4], [5]]


def test_openface_pose_convention_matches_our_rotation(shared_data):
    """OpenFace's X_/Y_/Z_ are R(pose) * shape + T: rotated back, the faces of a moving head line up."""
    t = read_features(shared_data / "openface" / "openface_demo.csv")
    frontal = F.build("landmarks", t).reshape(-1, 3, 68).transpose(0, 2, 1)
    raw = t.landmarks_3d - t.landmarks_3d.mean(axis=1, keepdims=True)
    assert np.degrees(np.ptp(t.pose_r[:, 2])) > 20  # the head rolls in this clip
    tilt_raw = np.abs(raw[:, 36, 1] - raw[:, 45, 1]).max()
    tilt_frontal = np.abs(frontal[:, 36, 1] - frontal[:, 45, 1]).max()
    assert tilt_raw > 25 and tilt_frontal < 5
    assert frontal.var(axis=0).mean() < 0.4 * raw.var(axis=0).mean()


def test_feature_kinds_come_from_the_registry(rng):
    """The built-in kinds are registered through the ``faceapp_features`` entry point like a plugin's,
    and each one honours the FeatureKind interface the training and model-file code rely on."""
    from faceapp.features.appearance import AppearanceKind
    from faceapp.plugins import registries

    reg = registries().feature_kinds
    assert reg.names() == ["aus", "landmarks", "distances", "appearance"]
    assert all(e.plugin == "faceapp_features" and e.package == "faceapp" for e in reg.entries())
    obs = [_posed(rng)[0] for _ in range(3)] + [Observation.failed()]
    table = FeatureTable.from_observations(obs)
    for kind in reg:
        assert isinstance(kind, F.FeatureKind) and kind.name and kind.description, kind
        assert isinstance(kind.transfers, bool) and isinstance(kind.needs_image, bool)
        if kind.needs_image:
            continue
        state = kind.load_state(kind.save_state(None))
        x = kind.from_table(table, state)
        assert x.shape == (4, len(kind.columns(state)))
        np.testing.assert_array_equal(kind.from_observation(obs[0], state), x[0])
        assert np.isnan(kind.from_observation(obs[3], state)).all()
    assert [k.name for k in reg if not k.transfers] == ["appearance"]
    app = reg.get("appearance")
    assert isinstance(app, AppearanceKind) and app.needs_image
    with pytest.raises(UserError, match="need the dataset's frames"):
        app.from_table(table, None)

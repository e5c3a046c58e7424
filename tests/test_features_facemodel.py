"""The generic 3D face and OpenFace's rotation convention."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.features.facemodel import (INTER_OCULAR_MM, MIRROR, MODEL_MM, camera_matrix, euler_to_matrix,
                               inter_ocular, matrix_to_euler)


def _rx(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _ry(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])


def _rz(a):
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def test_euler_is_rx_ry_rz_and_inverts(rng):
    for r in rng.uniform(-1.2, 1.2, (20, 3)):
        m = euler_to_matrix(r)
        np.testing.assert_allclose(m, _rx(r[0]) @ _ry(r[1]) @ _rz(r[2]), atol=1e-12)
        np.testing.assert_allclose(matrix_to_euler(m), r, atol=1e-9)
    batch = euler_to_matrix(np.zeros((4, 3)))
    assert batch.shape == (4, 3, 3) and np.allclose(batch, np.eye(3))


def test_model_is_a_symmetric_centred_face_in_mm():
    assert MODEL_MM.shape == (68, 3) and not MODEL_MM.flags.writeable
    np.testing.assert_allclose(MODEL_MM.mean(axis=0), 0, atol=1e-9)
    assert inter_ocular(MODEL_MM) == pytest.approx(INTER_OCULAR_MM)
    mirrored = MODEL_MM[MIRROR] * [-1, 1, 1]
    np.testing.assert_allclose(mirrored, MODEL_MM, atol=1e-9)
    assert (MIRROR[MIRROR] == np.arange(68)).all()
    y = MODEL_MM[:, 1]
    assert y[19] < y[37] < y[30] < y[51] < y[57] < y[8]   # brow, eye, nose tip, lips, chin: top to bottom
    z = MODEL_MM[:, 2]
    assert z[30] == z.min() and z[0] > z[36]              # nose tip nearest the camera, outline behind
    assert MODEL_MM[36, 0] < 0 < MODEL_MM[45, 0]          # landmark 36 on the image's left


def test_camera_guess_is_openface_default():
    k = camera_matrix(640, 480)
    np.testing.assert_allclose(k, [[500, 0, 320], [0, 500, 240], [0, 0, 1]])
    assert camera_matrix(1280, 720)[0, 0] == 1000
    assert camera_matrix(640, 480, focal_px=800)[1, 1] == 800

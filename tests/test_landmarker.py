"""The ``landmarker`` extractor (issue 20 item 1: FaceLandmarker's blendshapes from a plain camera):
the vendored models, the crop geometry, and on real pixels: the simulated head's actuators move the
blendshapes that name them, a rolled face reads as the upright one, a face that leaves is dropped,
and a mirror session through it takes the AU route and writes human.csv by ARKit name."""
from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path

import cv2
import numpy as np
import pytest

import faceapp_head_sim
from faceapp.data.observation import BLENDSHAPE_NAMES
from faceapp.hardware.camera import Frame
from faceapp.live.au_route import choose_route, signal_source
from faceapp.plugins import registries
from faceapp_landmarker import blendshapes, mesh
from faceapp_landmarker.extractor import LandmarkerExtractor
from faceapp_landmarker.mesh import Roi, roi_from_mesh

from au_route_fixtures import tiny_au_mirror_model

ASSETS = Path(faceapp_head_sim.__file__).parent
VIDEO = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "video" / "pexels_woman_expressions.mp4"


def shape(values: np.ndarray, name: str) -> float:
    return float(values[BLENDSHAPE_NAMES.index(name)])


@pytest.fixture(scope="module")
def photo() -> np.ndarray:
    """The simulated head's face photo (a real photograph) at 640x480."""
    return cv2.resize(cv2.imread(str(ASSETS / "face.png")), (640, 480), interpolation=cv2.INTER_CUBIC)


@pytest.fixture(scope="module")
def sim():
    """The simulated head, its transport and camera, and a function from a pose to the landmarker's
    blendshapes of the settled face."""
    reg = registries()
    head = reg.heads.get("simulated")
    tr = reg.transports.get("sim").open(head)
    cam = reg.frame_sources.get("sim").open("sim", head=head, transport=tr)
    ex = reg.extractors.get("landmarker").create()

    def read(values: np.ndarray) -> np.ndarray:
        tr.send_now(values)
        tr.clock.sleep(head.settle)
        cam.flush()
        obs = ex.extract(cam.read())
        assert obs.success and obs.has_blendshapes
        return obs.blendshapes

    yield head, read
    cam.close()
    tr.close()


def test_vendored_models_match_their_checksums_and_licence():
    models = mesh.MODELS_DIR
    sums = dict(line.split()[::-1] for line in (models / "SHA256SUMS").read_text().splitlines() if line.strip())
    assert set(sums) == {mesh.MESH_FILE, blendshapes.BLENDSHAPES_FILE}
    for name, digest in sums.items():
        assert hashlib.sha256((models / name).read_bytes()).hexdigest() == digest, name
    assert "Apache License" in (models / "LICENSE").read_text()
    assert "face_landmarker.task" in (models / "PROVENANCE.md").read_text()


def test_outputs_map_onto_the_arkit_names():
    """51 of the network's 52 outputs are ARKit shapes (``_neutral`` is not), each placed once."""
    idx = [blendshapes.arkit_index(n) for n in blendshapes.OUTPUT_NAMES]
    assert idx[0] is None and None not in idx[1:]
    assert len(set(idx[1:])) == 51 and BLENDSHAPE_NAMES.index("TongueOut") not in idx
    assert len(blendshapes.SUBSET) == 146 and max(blendshapes.SUBSET) == 477


def test_roi_maps_the_crop_onto_the_rotated_square():
    roi = Roi(300.0, 200.0, 128.0, math.radians(30))
    a = roi.to_image()
    centre = a @ [mesh.INPUT / 2, mesh.INPUT / 2, 1]
    np.testing.assert_allclose(centre, [300, 200])
    step = a @ [mesh.INPUT, mesh.INPUT / 2, 1] - centre            # the crop's x axis in the image
    np.testing.assert_allclose(step, 64 * np.array([math.cos(math.radians(30)), math.sin(math.radians(30))]))
    # points spread along the rolled face give back the same centre and roll
    c, s = math.cos(0.3), math.sin(0.3)
    pts = np.zeros((mesh.N_POINTS, 3))
    pts[:, :2] = np.random.default_rng(0).uniform(-40, 40, (mesh.N_POINTS, 2))
    pts[mesh.EYE_CORNERS[0], :2], pts[mesh.EYE_CORNERS[1], :2] = (-30, 0), (30, 0)
    pts[:, :2] = pts[:, :2] @ np.array([[c, s], [-s, c]]) + [100, 50]
    back = roi_from_mesh(pts)
    assert back.angle == pytest.approx(0.3)
    assert abs(back.cx - 100) < 1 and abs(back.cy - 50) < 1 and back.side == pytest.approx(80 * mesh.ROI_SCALE, rel=0.05)


def test_finds_the_photo_and_reads_its_rest_face(photo):
    ex = LandmarkerExtractor()
    obs = ex.extract(Frame(photo, t=0.0, index=3))
    assert obs.success and obs.has_blendshapes and obs.frame == 3
    assert obs.confidence > 0.9
    assert np.all((obs.blendshapes >= 0) & (obs.blendshapes <= 1))
    x, y, w, h = obs.face_box
    assert 150 < x + w / 2 < 500 and 100 < y + h / 2 < 400 and w > 120
    # no 68 landmarks, no AU estimates: the observation is a blendshape frame, as an iPhone's
    assert not np.isfinite(obs.landmarks_2d).any() and not obs.has_aus
    # the next frame is tracked from this one's mesh, not searched for again
    again = ex.extract(Frame(photo, t=0.033, index=4))
    assert again.success and ex.searches == 1
    np.testing.assert_allclose(again.blendshapes, obs.blendshapes, atol=0.05)


def test_a_rolled_face_reads_as_the_upright_one(photo):
    """The crop turns with the face: the same photo rolled 25 degrees gives the same shapes."""
    upright = LandmarkerExtractor().extract(Frame(photo, t=0.0, index=0))
    turn = cv2.getRotationMatrix2D((320, 240), 25, 1.0)
    rolled = cv2.warpAffine(photo, turn, (640, 480), borderMode=cv2.BORDER_REPLICATE)
    ex = LandmarkerExtractor()
    obs = [ex.extract(Frame(rolled, t=i / 30, index=i)) for i in range(3)]
    assert all(o.success for o in obs)
    assert math.degrees(ex._roi.angle) == pytest.approx(-25, abs=4)      # noqa: SLF001
    assert np.abs(obs[-1].blendshapes - upright.blendshapes).max() < 0.12


def test_a_face_that_leaves_is_dropped_not_carried_over(photo):
    ex = LandmarkerExtractor()
    assert ex.extract(Frame(photo, t=0.0, index=0)).success
    blank = np.full_like(photo, 127)
    noise = np.random.default_rng(3).integers(0, 256, photo.shape, dtype=np.uint8)
    for i, img in enumerate((blank, noise), start=1):
        obs = ex.extract(Frame(img, t=i / 30, index=i))
        assert not obs.success and not np.isfinite(obs.blendshapes).any()
    assert ex.extract(Frame(photo, t=0.1, index=3)).success             # and found again


def test_the_simulated_heads_actuators_move_the_shapes_that_name_them(sim):
    """Each actuator, at its maximum, raises the ARKit shapes of its AU well above the rest pose's
    highest reading (ten rest frames: the servos' backlash moves the face a little each time)."""
    head, read = sim
    rest = np.array([read(head.neutral) for _ in range(6)]).max(axis=0)

    def moved(actuator: str) -> np.ndarray:
        v = head.neutral.astype(float).copy()
        v[head.index(actuator)] = head.actuator(actuator).max
        return read(v)

    cases = {"jaw_down": ("JawOpen",), "upper_eyelid_down": ("EyeBlinkLeft", "EyeBlinkRight"),
             "mouth_corner_up": ("MouthSmileLeft", "MouthSmileRight"),
             "eyebrow_up": ("BrowInnerUp", "BrowOuterUpLeft", "BrowOuterUpRight"),
             "lip_shrink": ("MouthPucker",), "mouth_corner_back": ("MouthStretchLeft", "MouthStretchRight")}
    for actuator, names in cases.items():
        values = moved(actuator)
        for name in names:
            assert shape(values, name) > shape(rest, name) + 0.15, (actuator, name)


def test_mirror_session_through_it_takes_the_au_route(tmp_path):
    from faceapp.learn.modelfile import save_model
    from faceapp.cli import main

    est, meta = tiny_au_mirror_model(40, seed=5)
    model = save_model(tmp_path / "m.faceapp", est, meta)
    out = tmp_path / "run"
    code = main(["mirror", "--model", str(model), "--camera", "sim-person:identity=1,seed=3", "--frames", "40",
                 "--extractor", "landmarker", "--head", "simulated", "--out", str(out), "--json"])
    assert code == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["route"] == "au" and summary["alignment_state"]["signal"] == "blendshapes"
    assert summary["frames_with_face"] == 40 and summary["smoothing"] != "none"
    header = (out / "human.csv").read_text().splitlines()[0].split(",")
    assert header[3:] == list(BLENDSHAPE_NAMES)
    # --route geometric cannot read blendshapes: refused before the first frame, naming the extractor
    assert main(["mirror", "--model", str(model), "--camera", "sim-person", "--frames", "5", "--extractor",
                 "landmarker", "--route", "geometric", "--head", "simulated"]) != 0


def test_signal_source_asks_the_extractor_only_for_camera_frames():
    class Camera:
        groups = None

    class File:
        groups = ("landmarks_3d", "pose", "aus")

    ex = LandmarkerExtractor()
    assert signal_source(Camera(), ex) is ex
    assert signal_source(File(), ex).groups == File.groups
    assert signal_source(Camera(), object()).__class__ is Camera

    class Model:
        au_route = {"aus": ["AU12"]}

    with pytest.raises(Exception):
        choose_route("geometric", Model(), ex)


@pytest.mark.skipif(not VIDEO.is_file(), reason="the shared real clip is not here")
def test_the_real_clip_is_followed_and_its_smile_read():
    cap = cv2.VideoCapture(str(VIDEO))
    ex = LandmarkerExtractor()
    smiles, found = [], 0
    for i in range(0, 120):
        ok, img = cap.read()
        if not ok:
            break
        obs = ex.extract(Frame(img, t=i / 30, index=i))
        found += obs.success
        if obs.success:
            smiles.append(shape(obs.blendshapes, "MouthSmileLeft"))
    cap.release()
    assert found >= 115
    assert max(smiles) - min(smiles) > 0.3      # she smiles and stops within the first 4 s


def test_extraction_to_a_feature_file_is_refused_with_the_reason(tmp_path, photo):
    """A feature file holds OpenFace's columns, not blendshapes: extraction says so, writes nothing
    (a dataset's extraction goes through the same check, ``extraction.extractor_kind``)."""
    from faceapp.features.inputs import extract_file
    from faceapp.util.errors import UserError

    img = tmp_path / "face.png"
    cv2.imwrite(str(img), photo)
    out = tmp_path / "f.csv"
    with pytest.raises(UserError, match="gives ARKit blendshapes only"):
        extract_file(img, "landmarker", out=out)
    assert not out.exists()

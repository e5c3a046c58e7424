"""``faceapp extract DIR`` (resumable, one row per sample) and ``faceapp extract-file``."""
from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from faceapp.cli import main
from faceapp.data.dataset import FEATURES_DIR, FRAMES_DIR, frame_name
from faceapp.data.featurecolumns import COLUMNS
from faceapp.data.featurefile import read_features
from helpers import BLANK_ROWS, make_dataset





@pytest.fixture(scope="module")
def dataset_template(tmp_path_factory):
    return make_dataset(tmp_path_factory.mktemp("ds") / "d")


@pytest.fixture
def dataset(dataset_template, tmp_path):
    import shutil

    dst = tmp_path / "d"
    shutil.copytree(dataset_template, dst)
    return dst


def _run(capsys, *argv: str) -> tuple[int, str, str]:
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def test_extract_writes_one_row_per_sample(dataset, capsys):
    code, out, err = _run(capsys, "extract", str(dataset), "--extractor", "dlib68", "--json")
    assert code == 0, err
    res = json.loads(out)
    assert res["rows"] == 12 and res["written"] == 12 and res["rows_before"] == 0 and res["complete"]
    assert res["faces"] == 10
    assert "extract dlib68" in err and "12/12" in err        # progress on stderr
    path = dataset / FEATURES_DIR / "dlib68.csv"
    assert path.read_text().split("\n")[0].split(", ") == list(COLUMNS)
    table = read_features(path)
    assert len(table) == 12
    np.testing.assert_array_equal(table.frame, np.arange(1, 13))
    expect = np.ones(12, bool)
    expect[list(BLANK_ROWS)] = False
    np.testing.assert_array_equal(table.success, expect)
    # Run again: nothing to do, nothing rewritten.
    before = path.read_bytes()
    code, out, _ = _run(capsys, "extract", str(dataset), "--extractor", "dlib68")
    assert code == 0 and "already complete" in out and path.read_bytes() == before


def test_extract_resumes_after_an_interruption(dataset, capsys):
    assert _run(capsys, "extract", str(dataset), "--quiet")[0] == 0
    path = dataset / FEATURES_DIR / "dlib68.csv"
    full = read_features(path)
    lines = path.read_text().split("\n")
    # Keep the header and 7 rows, plus half of the 8th: a killed run.
    path.write_text("\n".join(lines[:8]) + "\n" + lines[8][:40])
    code, out, err = _run(capsys, "extract", str(dataset), "--json", "--quiet")
    assert code == 0, err
    res = json.loads(out)
    assert res["rows_before"] == 7 and res["written"] == 5 and res["complete"]
    again = read_features(path)
    np.testing.assert_array_equal(again.frame, np.arange(1, 13))
    np.testing.assert_array_equal(again.success, full.success)
    # What a resume guarantees: rows before the resume point are byte-identical, the file is complete
    # (one row per sample).  Here the resume point (row 7) lies inside dlib68's neutral-face frames
    # (10), so the replay runs straight on to it and the tracker and AU baseline are exactly those of
    # an uninterrupted run: the rows after it are identical too.
    assert path.read_text().split("\n")[:8] == lines[:8]
    assert len(again) == 12
    np.testing.assert_array_equal(again.landmarks_2d, full.landmarks_2d)
    np.testing.assert_array_equal(again.aus, full.aus)


def test_extract_resume_after_the_neutral_frames_is_the_same_as_one_run(dataset, tmp_path):
    from faceapp.features.extraction import extract_dataset

    opts = {"neutral_frames": 3}
    extract_dataset(dataset, "dlib68", progress=False, options=opts)
    path = dataset / FEATURES_DIR / "dlib68.csv"
    full = read_features(path)
    lines = path.read_text().split("\n")
    path.write_text("\n".join(lines[:8]) + "\n")
    res = extract_dataset(dataset, "dlib68", progress=False, options=opts)
    assert res.rows_before == 7 and res.written == 5 and res.complete
    again = read_features(path)
    assert path.read_text().split("\n")[:8] == lines[:8]     # kept byte for byte
    np.testing.assert_array_equal(again.frame, np.arange(1, 13))
    np.testing.assert_array_equal(again.success, full.success)
    # The chunk the resume point lies in is replayed from its start: the same file as one run.
    assert path.read_text().split("\n") == lines


def test_extract_refuses_a_broken_dataset_without_losing_rows(dataset, capsys):
    (dataset / FRAMES_DIR / frame_name(5, "jpg")).unlink()
    code, out, err = _run(capsys, "extract", str(dataset), "--quiet")
    assert code == 2 and "000005.jpg is missing" in err and "Traceback" not in err
    table = read_features(dataset / FEATURES_DIR / "dlib68.csv")
    assert len(table) == 5  # rows before the gap are kept; a rerun continues from there


def test_extract_undecodable_frame_is_a_row_without_a_face(dataset, capsys):
    (dataset / FRAMES_DIR / frame_name(4, "jpg")).write_bytes(b"not a jpeg")
    code, out, err = _run(capsys, "extract", str(dataset), "--quiet", "--json")
    assert code == 0 and "could not decode" in err
    res = json.loads(out)
    assert res["unreadable"][0].endswith("000004.jpg")
    assert not read_features(dataset / FEATURES_DIR / "dlib68.csv").success[4]


def test_extract_errors(tmp_path, dataset, capsys):
    code, _, err = _run(capsys, "extract", str(tmp_path / "nope"))
    assert code == 2 and "does not exist" in err
    code, _, err = _run(capsys, "extract", str(dataset), "--extractor", "nosuch")
    assert code == 2 and "unknown extractor 'nosuch'" in err and "dlib68" in err
    (dataset / FEATURES_DIR).mkdir(exist_ok=True)
    foreign = dataset / FEATURES_DIR / "dlib68.csv"
    foreign.write_text("something, else\n1, 2\n")
    code, _, err = _run(capsys, "extract", str(dataset), "--quiet")
    assert code == 2 and "not written by faceapp" in err
    assert foreign.read_text() == "something, else\n1, 2\n"


def test_extract_file_image_and_out(dataset, tmp_path, capsys):
    img = dataset / FRAMES_DIR / frame_name(0, "jpg")
    out_csv = tmp_path / "one.csv"
    code, out, err = _run(capsys, "extract-file", str(img), "--extractor", "dlib68", "--out", str(out_csv), "--json")
    assert code == 0, err
    s = json.loads(out)
    assert s["frames"] == 1 and s["frames_with_face"] == 1 and s["type"] == "image"
    assert s["groups"] == ["pose", "landmarks_2d", "landmarks_3d", "aus"] and s["aus_are_estimates"]
    assert len(read_features(out_csv)) == 1
    # An existing --out is not replaced without --force.
    code, _, err = _run(capsys, "extract-file", str(img), "--out", str(out_csv))
    assert code == 2 and "already exists" in err
    code, out, _ = _run(capsys, "extract-file", str(img), "--out", str(out_csv), "--force")
    assert code == 0 and "estimate" in out


def test_extract_file_video(dataset, tmp_path, capsys):
    video = tmp_path / "clip.avi"
    frames = [cv2.imread(str(dataset / FRAMES_DIR / frame_name(r, "jpg"))) for r in range(6)]
    vw = cv2.VideoWriter(str(video), cv2.VideoWriter_fourcc(*"MJPG"), 10, (640, 480))
    for f in frames:
        vw.write(f)
    vw.release()
    code, out, err = _run(capsys, "extract-file", str(video), "--json", "--quiet")
    assert code == 0, err
    s = json.loads(out)
    assert s["type"] == "video" and s["frames"] == 6 and s["frames_with_face"] == 5  # row 3 is blank


def test_extract_file_image_folder(dataset, tmp_path, capsys):
    import shutil

    folder = tmp_path / "imgs"
    folder.mkdir()
    for r in (0, 3, 6):
        shutil.copy(dataset / FRAMES_DIR / frame_name(r, "jpg"), folder / frame_name(r, "jpg"))
    (folder / "notes.txt").write_text("not an image")
    code, out, err = _run(capsys, "extract-file", str(folder), "--json", "--quiet", "--out", str(tmp_path / "f.csv"))
    assert code == 0, err
    s = json.loads(out)
    assert s["type"] == "folder" and s["frames"] == 3 and s["frames_with_face"] == 2
    np.testing.assert_array_equal(read_features(tmp_path / "f.csv").success, [True, False, True])


def test_extract_file_errors(tmp_path, shared_data, capsys):
    code, _, err = _run(capsys, "extract-file", str(tmp_path / "none.png"))
    assert code == 2 and "does not exist" in err
    code, _, err = _run(capsys, "extract-file", str(shared_data / "openface" / "openface_demo.csv"),
                        "--extractor", "dlib68")
    assert code == 2 and "only the openface extractor reads" in err
    junk = tmp_path / "junk.mp4"
    junk.write_bytes(b"\x00" * 100)
    code, _, err = _run(capsys, "extract-file", str(junk), "--quiet")
    assert code == 2 and "cannot open" in err
    bad = tmp_path / "bad.png"
    bad.write_bytes(b"nope")
    code, _, err = _run(capsys, "extract-file", str(bad))
    assert code == 2 and "cannot read image" in err


def test_extract_file_out_needs_an_existing_writable_folder(tmp_path, capsys):
    src = Path("/work/shared/data/openface/openface_demo.csv")
    if not src.is_file():
        pytest.skip("no OpenFace demo CSV")
    blocker = tmp_path / "cap.png"
    blocker.write_bytes(b"x")
    for out, msg in ((blocker / "x.csv", "is a file, not a folder"),
                     (tmp_path / "nope" / "x.csv", f"folder {tmp_path / 'nope'} does not exist")):
        code, _, err = _run(capsys, "extract-file", str(src), "--extractor", "openface", "--out", str(out))
        assert code == 2 and msg in err and "Traceback" not in err
    assert not (tmp_path / "nope").exists()

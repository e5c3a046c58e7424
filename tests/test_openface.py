"""The ``openface`` extractor: OpenFace CSV files, and running OpenFace's programs when present.

OpenFace itself (a C++ build) is not installed here, so the tests that run "the binary" put a small
stand-in program named ``FeatureExtraction`` / ``FaceLandmarkImg`` on PATH.  It follows OpenFace's
command line (``-f``/``-fdir``, ``-out_dir``) and writes OpenFace-format rows cut from real
OpenFace output (``tests/data/features``), which checks our command lines, file discovery and
row mapping; it does not check OpenFace.
"""
from __future__ import annotations

import csv
import json
import os
import stat
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest

from faceapp.hardware.camera import Frame
from faceapp.cli import main
from faceapp.data.dataset import FRAMES_DIR, SAMPLES_FILE, format_sample_row, frame_name, samples_header, write_meta
from faceapp.util.errors import UserError
from faceapp.data.featurefile import read_features
from faceapp.data.observation import AU_NAMES
from faceapp.plugins import registries
from faceapp_openface import runner

DATA = Path(__file__).parent / "data" / "features"

FAKE = r'''#!{python}
"""Stand-in for OpenFace's {tool}: writes fixture rows in OpenFace's format."""
import os, sys
from pathlib import Path
args = sys.argv[1:]
if os.environ.get("FAKE_OPENFACE_FAIL"):
    print("Could not find the HAAR face detector location", file=sys.stderr)
    sys.exit(1)
mode = "-fdir" if "-fdir" in args else "-f"
src = Path(args[args.index(mode) + 1])
out = Path(args[args.index("-out_dir") + 1])
assert {{"-2Dfp", "-3Dfp", "-pose", "-aus"}} <= set(args), args
Path(os.environ["FAKE_OPENFACE_LOG"]).write_text(" ".join(args))
fixture = Path({fixture!r})
lines = fixture.read_text().splitlines()
if {tool!r} == "FaceLandmarkImg":
    (out / (src.stem + ".csv")).write_text("\n".join(lines) + "\n")
    sys.exit(0)
n = len([p for p in src.iterdir()]) if mode == "-fdir" else 3
rows = [lines[1 + i % (len(lines) - 1)].split(", ") for i in range(n)]
for i, r in enumerate(rows):
    r[0] = str(i + 1)
name = src.name if mode == "-fdir" else src.stem
(out / (name + ".csv")).write_text("\n".join([lines[0]] + [", ".join(r) for r in rows]) + "\n")
'''


@pytest.fixture
def no_openface(monkeypatch, tmp_path):
    empty = tmp_path / "emptybin"
    empty.mkdir()
    monkeypatch.setenv("PATH", str(empty))
    monkeypatch.delenv(runner.ENV_VAR, raising=False)


@pytest.fixture
def fake_openface(monkeypatch, tmp_path):
    """Fake FeatureExtraction and FaceLandmarkImg in a folder on PATH; returns (folder, log file)."""
    bindir = tmp_path / "openface_bin"
    bindir.mkdir()
    for tool, fixture in (("FeatureExtraction", "openface20_no_face_id.csv"), ("FaceLandmarkImg", "facelandmarkimg.csv")):
        exe = bindir / tool
        exe.write_text(FAKE.format(python=sys.executable, tool=tool, fixture=str(DATA / fixture)))
        exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    log = tmp_path / "openface_args.txt"
    monkeypatch.setenv("FAKE_OPENFACE_LOG", str(log))
    monkeypatch.setenv("PATH", str(bindir) + os.pathsep + os.environ.get("PATH", ""))
    monkeypatch.delenv(runner.ENV_VAR, raising=False)
    return bindir, log


def _fixture_rows(name: str) -> tuple[list[str], np.ndarray]:
    with open(DATA / name, newline="") as fh:
        rows = list(csv.reader(fh, skipinitialspace=True))
    return rows[0], np.array([[float(v) for v in r] for r in rows[1:]])


def test_registered():
    kind = registries().extractors.get("openface")
    assert "OpenFace" in kind.description


def test_missing_binary_says_how_to_get_it(no_openface):
    msg = runner.available()
    assert msg and "FeatureExtraction" in msg and "OPENFACE_BIN" in msg
    assert "github.com/TadasBaltrusaitis/OpenFace" in msg and "cmake" in msg
    ex = registries().extractors.get("openface").create()
    with pytest.raises(UserError, match="OpenFace 2.x is not installed"):
        ex.extract(Frame(np.zeros((48, 64, 3), np.uint8)))
    with pytest.raises(UserError, match="OPENFACE_BIN"):
        ex.extract_video("whatever.mp4")


def test_bad_openface_bin_is_named(no_openface, monkeypatch, tmp_path):
    monkeypatch.setenv(runner.ENV_VAR, str(tmp_path / "nowhere"))
    msg = runner.available()
    assert f"OPENFACE_BIN={tmp_path / 'nowhere'} does not point" in msg


def test_cli_video_without_openface_is_a_clear_error(no_openface, tmp_path, capsys):
    video = tmp_path / "v.avi"
    video.write_bytes(b"\x00")
    assert main(["extract-file", str(video), "--extractor", "openface"]) == 2
    err = capsys.readouterr().err
    assert "extractor 'openface' is not available" in err and "Traceback" not in err


def test_demo_csv_values(shared_data):
    src = shared_data / "openface" / "openface_demo.csv"
    obs = runner.read_observations(src)
    assert len(obs) == 490 and all(o.success for o in obs)
    with open(src, newline="") as fh:
        rows = list(csv.reader(fh, skipinitialspace=True))
    header, row = rows[0], [float(v) for v in rows[101]]
    col = {c: row[j] for j, c in enumerate(header)}
    o = obs[100]
    assert o.frame == 101 and o.timestamp == col["timestamp"] and o.confidence == col["confidence"]
    np.testing.assert_array_equal(o.landmarks_2d[:, 0], [col[f"x_{i}"] for i in range(68)])
    np.testing.assert_array_equal(o.landmarks_3d[:, 2], [col[f"Z_{i}"] for i in range(68)])
    np.testing.assert_array_equal(o.pose_r, [col["pose_Rx"], col["pose_Ry"], col["pose_Rz"]])
    np.testing.assert_array_equal(o.aus, [col[f"{a}_r"] for a in AU_NAMES])


def test_cli_reads_the_demo_file(shared_data, tmp_path, capsys):
    src = shared_data / "openface" / "openface_demo.csv"
    out_csv = tmp_path / "copy.csv"
    assert main(["extract-file", str(src), "--extractor", "openface", "--json", "--out", str(out_csv)]) == 0
    s = json.loads(capsys.readouterr().out)
    assert s["frames"] == 490 and s["frames_with_face"] == 490
    assert "aus" in s["groups"] and "landmarks_3d" in s["groups"] and not s["aus_are_estimates"]
    a, b = read_features(src), read_features(out_csv)
    assert a.columns == b.columns
    for c in a.columns:
        np.testing.assert_array_equal(a.data[c], b.data[c], err_msg=c)


def test_batch_of_frames_through_feature_extraction(fake_openface, tmp_path):
    bindir, log = fake_openface
    assert runner.available() is None and runner.find_binary() == bindir / "FeatureExtraction"
    img = np.full((48, 64, 3), 128, np.uint8)
    paths = []
    for i in range(4):
        p = tmp_path / f"img{i}.jpg"
        cv2.imwrite(str(p), img)
        paths.append(p)
    obs = registries().extractors.get("openface").create().extract_files(paths)
    assert [o.success for o in obs] == [True, False, True, True]  # fixture row 2 has success = 0
    assert [o.frame for o in obs] == [0, 1, 2, 3]
    header, rows = _fixture_rows("openface20_no_face_id.csv")
    np.testing.assert_array_equal(obs[2].landmarks_3d[:, 0], rows[2, [header.index(f"X_{i}") for i in range(68)]])
    args = log.read_text().split()
    assert args[0] == "-fdir" and "-out_dir" in args


def test_single_image_takes_the_most_confident_face(fake_openface):
    o = runner.OpenFaceExtractor().extract(Frame(np.zeros((48, 64, 3), np.uint8), t=2.5, index=9))
    assert o.success and o.confidence == 0.98 and o.frame == 9 and o.timestamp == 2.5
    assert fake_openface[1].read_text().split()[0] == "-f"


def test_openface_bin_may_name_the_folder_or_program(fake_openface, monkeypatch):
    bindir, _ = fake_openface
    monkeypatch.setenv("PATH", "/nonexistent")
    monkeypatch.setenv(runner.ENV_VAR, str(bindir))
    assert runner.find_binary() == bindir / "FeatureExtraction"
    monkeypatch.setenv(runner.ENV_VAR, str(bindir / "FeatureExtraction"))
    assert runner.find_binary("FaceLandmarkImg") == bindir / "FaceLandmarkImg"


def test_a_failing_run_reports_openface_output(fake_openface, monkeypatch):
    monkeypatch.setenv("FAKE_OPENFACE_FAIL", "1")
    with pytest.raises(UserError, match=r"(?s)FaceLandmarkImg failed .*exit code 1.*HAAR face detector"):
        runner.OpenFaceExtractor().extract(Frame(np.zeros((48, 64, 3), np.uint8)))


def test_extract_dataset_with_openface(fake_openface, tmp_path, capsys):
    reg = registries()
    head = reg.heads.get("simulated")
    ds = tmp_path / "ds"
    (ds / FRAMES_DIR).mkdir(parents=True)
    lines = [",".join(samples_header(head.names)) + "\n"]
    for r in range(5):
        name = frame_name(r, "png")
        cv2.imwrite(str(ds / FRAMES_DIR / name), np.full((48, 64, 3), 10 * r, np.uint8))
        lines.append(format_sample_row(r, "neutral", 0, r / 30, head.neutral, name))
    (ds / SAMPLES_FILE).write_text("".join(lines))
    write_meta(ds, {"format": 1, "status": "complete", "head": head.to_dict(), "protocol": {}, "seed": 0})
    assert main(["extract", str(ds), "--extractor", "openface", "--json", "--quiet"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert res["written"] == 5 and res["faces"] == 3
    table = read_features(ds / "features" / "openface.csv")
    np.testing.assert_array_equal(table.frame, [1, 2, 3, 4, 5])
    np.testing.assert_array_equal(table.success, [True, False, True, True, False])

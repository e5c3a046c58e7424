"""OpenFace 2.x feature files: exact columns, round trips, and robust reading of OpenFace's variants."""
from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from faceapp.util.errors import UserError
from faceapp.data.featurecolumns import AU_COLUMNS, COLUMNS, describe_columns
from faceapp.data.featurefile import FeatureTable, parse_features, read_features
from faceapp.data.featurewriter import FeatureAppender, write_features
from faceapp.data.observation import AU_NAMES, Observation

DATA = Path(__file__).parent / "data" / "features"


def _obs(rng: np.random.Generator, i: int, success: bool = True) -> Observation:
    if not success:
        return Observation.failed(frame=i, timestamp=i / 30)
    return Observation(success=True, confidence=float(rng.uniform(0.5, 1)),
                       landmarks_2d=rng.uniform(0, 640, (68, 2)), landmarks_3d=rng.normal(0, 50, (68, 3)) + [0, 0, 400],
                       pose_t=rng.normal(0, 100, 3), pose_r=rng.normal(0, 0.2, 3), aus=rng.uniform(0, 5, 17),
                       frame=i, timestamp=i / 30)


def _same_obs(a: Observation, b: Observation) -> None:
    assert a.success == b.success
    for name in ("landmarks_2d", "landmarks_3d", "pose_t", "pose_r", "aus"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    if a.success:
        assert a.confidence == b.confidence
        assert a.timestamp == b.timestamp


def _raw(path: Path) -> tuple[list[str], list[list[float]]]:
    """An independent reader: Python's csv module, stripping OpenFace's spaces."""
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh, skipinitialspace=True))
    return rows[0], [[float(v) for v in r] for r in rows[1:]]


def test_header_is_openface_names_in_openface_order(tmp_path, rng):
    path = write_features(tmp_path / "f.csv", [_obs(rng, 0)])
    header = path.read_text().split("\n")[0]
    assert header.startswith("frame, face_id, timestamp, confidence, success, pose_Tx, pose_Ty, pose_Tz, "
                             "pose_Rx, pose_Ry, pose_Rz, x_0, x_1,")
    cols = header.split(", ")
    assert cols == list(COLUMNS)
    assert len(cols) == 5 + 6 + 136 + 204 + 17
    assert cols.index("y_0") == cols.index("x_67") + 1
    assert cols.index("X_0") == cols.index("y_67") + 1
    assert cols.index("Z_67") + 1 == cols.index("AU01_r")
    assert cols[-17:] == [f"{a}_r" for a in AU_NAMES] == list(AU_COLUMNS)


def test_round_trip_is_identical(tmp_path, rng):
    obs = [_obs(rng, i, success=(i != 2)) for i in range(6)]
    path = write_features(tmp_path / "f.csv", obs)
    table = read_features(path)
    assert len(table) == 6
    np.testing.assert_array_equal(table.frame, np.arange(1, 7))  # 1-based like OpenFace
    np.testing.assert_array_equal(table.success, [True, True, False, True, True, True])
    for a, b in zip(obs, table.observations()):
        _same_obs(a, b)
    # Written again from the table: byte for byte the same file.
    again = write_features(tmp_path / "g.csv", table)
    assert again.read_text() == path.read_text()


def test_failed_rows_are_zeros_like_openface_and_read_as_failed(tmp_path, rng):
    path = write_features(tmp_path / "f.csv", [_obs(rng, 0, success=False)])
    header, rows = _raw(path)
    row = dict(zip(header, rows[0]))
    assert row["success"] == 0 and row["confidence"] == 0 and row["x_5"] == 0 and row["AU12_r"] == 0
    obs = read_features(path).observations()[0]
    assert not obs.success and np.isnan(obs.landmarks_3d).all()


def test_openface_file_values_and_rewrite(shared_data, tmp_path):
    src = shared_data / "openface" / "openface_demo.csv"
    table = read_features(src)
    header, rows = _raw(src)
    assert len(table) == 490 and table.columns == header and len(header) == 714
    raw = np.array(rows)
    for j, name in enumerate(header):
        np.testing.assert_array_equal(table.data[name], raw[:, j], err_msg=name)
    # Typed views line up with the named columns.
    assert table.landmarks_2d[10, 17, 0] == raw[10, header.index("x_17")]
    assert table.landmarks_2d[10, 17, 1] == raw[10, header.index("y_17")]
    assert table.landmarks_3d[3, 45, 2] == raw[3, header.index("Z_45")]
    assert table.pose_r[7, 1] == raw[7, header.index("pose_Ry")]
    assert table.aus[0, AU_NAMES.index("AU45")] == raw[0, header.index("AU45_r")]
    # Read and written back: same columns, same order, same values (gaze, p_*, AUxx_c included).
    out = write_features(tmp_path / "copy.csv", table)
    h2, rows2 = _raw(out)
    assert h2 == header
    np.testing.assert_array_equal(np.array(rows2), raw)


def test_openface_2_0_without_face_id_and_failed_row():
    table = read_features(DATA / "openface20_no_face_id.csv")
    assert "face_id" not in table.columns
    np.testing.assert_array_equal(table.success, [True, False, True])
    np.testing.assert_array_equal(table.face_id, [0, 0, 0])
    assert table.groups == ["pose", "landmarks_2d", "landmarks_3d", "aus"]
    obs = table.observations()
    assert obs[0].success and not obs[1].success and obs[2].success
    assert np.isnan(obs[1].aus).all() and np.isfinite(obs[2].aus).all()
    assert obs[0].face_box is not None


def test_facelandmarkimg_output_has_no_frame_or_success_column():
    table = read_features(DATA / "facelandmarkimg.csv")
    assert len(table) == 2
    np.testing.assert_array_equal(table.success, [True, True])
    np.testing.assert_array_equal(table.frame, [1, 2])
    np.testing.assert_array_equal(table.face_id, [0, 1])
    np.testing.assert_array_equal(table.confidence, [0.98, 0.61])
    assert table.has("landmarks_3d") and table.has("aus")


POSE = "pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry, pose_Rz"


def test_spaces_after_commas_are_optional():
    a = parse_features(f"frame, success, {POSE}\n1, 1, 1, 2, 3, 0.1, 0.2, 0.3\n2, 0, 0, 0, 0, 0, 0, 0\n")
    b = parse_features(f"{POSE.replace(', ', ',')},frame,success\n1,2,3,0.1,0.2,0.3,1,1\n0,0,0,0,0,0,2,0\n")
    assert a.columns[:2] == ["frame", "success"] and b.columns[-2:] == ["frame", "success"]
    np.testing.assert_array_equal(a.pose_t, b.pose_t)
    np.testing.assert_array_equal(a.pose_r, b.pose_r)
    np.testing.assert_array_equal(a.success, [True, False])


def test_partial_group_names_missing_columns(tmp_path, rng):
    path = write_features(tmp_path / "f.csv", [_obs(rng, 0)])
    header, rows = _raw(path)
    drop = {f"Z_{i}" for i in range(5, 68)}
    keep = [j for j, c in enumerate(header) if c not in drop]
    text = ", ".join(header[j] for j in keep) + "\n" + ", ".join(repr(rows[0][j]) for j in keep) + "\n"
    (tmp_path / "cut.csv").write_text(text)
    with pytest.raises(UserError) as exc:
        read_features(tmp_path / "cut.csv")
    msg = str(exc.value)
    assert "cut.csv" in msg and "3D landmarks columns are incomplete" in msg and "Z_5..Z_67" in msg


def test_required_group_missing_is_named():
    with pytest.raises(UserError, match=r"missing column\(s\) X_0\.\.X_67, Y_0\.\.Y_67, Z_0\.\.Z_67"):
        parse_features(f"frame, success, {POSE}\n1, 1, 1, 2, 3, 0, 0, 0\n", "pose.csv", require=("landmarks_3d",))


def test_bad_files_give_clear_errors(tmp_path):
    with pytest.raises(UserError, match="does not exist"):
        read_features(tmp_path / "nope.csv")
    with pytest.raises(UserError, match="empty file"):
        parse_features("", "e.csv")
    with pytest.raises(UserError, match="not an OpenFace feature file"):
        parse_features("step,kind,index,time,frame\n0,neutral,0,0.0,000000.jpg\n", "samples.csv")
    with pytest.raises(UserError, match=r"bad.csv, line 3, column pose_Ry: 'abc' is not a number"):
        parse_features(f"frame, success, {POSE}\n1, 1, 1, 2, 3, 0, 0, 0\n2, 1, 1, 2, 3, 0, abc, 0\n", "bad.csv")
    with pytest.raises(UserError, match=r"short.csv, line 2: expected 8 values"):
        parse_features(f"frame, success, {POSE}\n1, 1, 1, 2\n2, 1, 1, 2, 3, 0, 0, 0\n", "short.csv")
    with pytest.raises(UserError, match="duplicate column"):
        parse_features("frame, pose_Tx, pose_Tx\n1, 1, 1\n", "dup.csv")
    with pytest.raises(UserError, match=r"the head pose columns are incomplete: missing pose_Rz"):
        parse_features("pose_Tx, pose_Ty, pose_Tz, pose_Rx, pose_Ry\n1, 1, 1, 1, 1\n", "cut.csv")


def test_windows_nan_spellings_and_unfinished_last_line():
    t = parse_features(f"frame, success, {POSE}\n1, 1, 1, 2, 3, -nan(ind), 0, 0\n2, 1, 1, 2, 3, 1.#IND, 0, 0\n"
                       "3, 1, 1, 2, 3, 0.2, 0, 0\n4, 1, 1, 2", "x.csv")
    assert len(t) == 3  # the cut-off 4th row is dropped
    assert np.isnan(t.data["pose_Rx"][:2]).all() and t.data["pose_Rx"][2] == 0.2


def test_appender_resumes_and_matches_one_write(tmp_path, rng):
    obs = [_obs(rng, i, success=(i % 3 != 1)) for i in range(7)]
    whole = write_features(tmp_path / "whole.csv", obs)
    part = tmp_path / "part.csv"
    with FeatureAppender(part) as app:
        app.append(obs[:4])
    # A killed writer left half a line behind.
    with open(part, "a") as fh:
        fh.write("5, 0, 0.13, 0.9")
    with FeatureAppender(part) as app:
        assert app.rows == 4
        app.append(obs[4:])
    assert part.read_text() == whole.read_text()


def test_appender_refuses_a_foreign_file(tmp_path):
    f = tmp_path / "other.csv"
    f.write_text("a,b\n1,2\n")
    with pytest.raises(UserError, match="not written by faceapp"):
        FeatureAppender(f)
    assert f.read_text() == "a,b\n1,2\n"  # untouched


def test_table_rows_and_from_observations(rng):
    obs = [_obs(rng, i) for i in range(5)]
    t = FeatureTable.from_observations(obs)
    sub = t.rows([1, 3])
    np.testing.assert_array_equal(sub.landmarks_3d, np.stack([obs[1].landmarks_3d, obs[3].landmarks_3d]))
    np.testing.assert_array_equal(sub.frame, [2, 4])


def test_describe_columns():
    assert describe_columns(["X_0", "X_1", "X_2", "Z_7", "success"]) == "X_0..X_2, Z_7, success"
    assert describe_columns(["x_1", "x_2"]) == "x_1, x_2"


def test_writing_under_a_regular_file_is_a_user_error(tmp_path):
    blocker = tmp_path / "cap.png"
    blocker.write_bytes(b"x")
    with pytest.raises(UserError, match="cannot write .*cap.png"):
        write_features(blocker / "x.csv", [])
    with pytest.raises(UserError, match="cannot write .*cap.png"):
        FeatureAppender(blocker / "features" / "dlib68.csv")


def test_appender_on_an_unwritable_location_is_a_user_error(tmp_path, monkeypatch):
    import builtins

    real_open = builtins.open

    def read_only(path, mode="r", *a, **k):
        if any(c in mode for c in "wa+"):
            raise PermissionError(30, "Read-only file system", str(path))
        return real_open(path, mode, *a, **k)

    monkeypatch.setattr(builtins, "open", read_only)
    with pytest.raises(UserError, match="cannot write .*f.csv.*Read-only"):
        FeatureAppender(tmp_path / "f.csv")

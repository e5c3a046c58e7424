"""Reading dataset folders: the API the features and learning code use, and clear errors."""
from __future__ import annotations

import json

import numpy as np
import pytest

from faceapp.util.clock import VirtualClock
from faceapp.data.dataset import Dataset, format_value
from faceapp.util.errors import UserError
from faceapp.plugins import build_registries
from faceapp.data.record import Recording, RecordSettings
from faceapp.data.schedule import ScheduleParams, make_schedule
from faceapp.hardware.transport import NullTransport

from helpers import PoseCamera


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    head = build_registries().heads.get("alab-android")
    out = tmp_path_factory.mktemp("ds") / "d"
    t = NullTransport(head, clock=VirtualClock())
    Recording.create(out, head, RecordSettings(ScheduleParams(random_frames=3, seed=2)),
                     camera={"spec": "pose"}).run(t, PoseCamera(t))
    return head, out


def test_samples_arrays(recorded):
    head, out = recorded
    ds = Dataset.open(out)
    s = ds.samples()
    sched = make_schedule(head, ScheduleParams(random_frames=3, seed=2))
    assert len(s) == sched.total_frames == 108
    assert s.values.shape == (108, 14) and s.values.dtype == float
    assert s.names == tuple(head.names) and ds.actuator_names == head.names
    assert ds.learned_names == head.learned_names
    np.testing.assert_array_equal(s.column("jaw_down"), s.values[:, head.index("jaw_down")])
    assert set(s.kind.tolist()) == {"neutral", "interp", "random"}
    assert s.rows("random").size == 21
    assert ds.frame_path(s.frame[5]) == out / "frames" / "000005.jpg" == ds.frame_path(5)
    assert ds.features_path("dlib68") == out / "features" / "dlib68.csv"
    assert ds.complete and ds.seed == 2 and ds.protocol["random_frames"] == 3


def test_holds(recorded):
    _, out = recorded
    ds = Dataset.open(out)
    holds = ds.holds()
    assert [h.kind for h in holds] == (["neutral"] * 3 + ["random"]) * 3
    assert all(len(h.rows) == 7 for h in holds)
    s = ds.samples()
    for h in holds:
        assert (s.step[h.rows] == h.step).all() and (s.kind[h.rows] == h.kind).all()
        np.testing.assert_array_equal(s.values[h.rows], np.tile(h.values, (7, 1)))
    randoms = ds.holds(kinds=("random",))
    assert len(randoms) == 3 and randoms[0].rows.tolist() == list(range(25, 32))  # 3 x 7 neutral + 4 interp before it


def test_a_half_written_last_row_is_skipped(recorded, tmp_path):
    _, out = recorded
    import shutil

    copy = tmp_path / "copy"
    shutil.copytree(out, copy)
    with open(copy / "samples.csv", "a") as fh:
        fh.write("99,random,0,1.0,3")
    assert len(Dataset.open(copy).samples()) == 108


def test_errors_name_the_file(recorded, tmp_path):
    _, out = recorded
    with pytest.raises(UserError, match="does not exist"):
        Dataset.open(tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(UserError, match="dataset.json is missing"):
        Dataset.open(tmp_path / "empty")
    import shutil

    bad = tmp_path / "bad"
    shutil.copytree(out, bad)
    (bad / "dataset.json").write_text("{ not json")
    with pytest.raises(UserError, match=r"bad/dataset.json is not valid JSON"):
        Dataset.open(bad)
    meta = json.loads((out / "dataset.json").read_text())
    (bad / "dataset.json").write_text(json.dumps({**meta, "format": 7}))
    with pytest.raises(UserError, match="format 7 is not supported"):
        Dataset.open(bad)
    (bad / "dataset.json").write_text(json.dumps(meta))
    lines = (bad / "samples.csv").read_text().splitlines()
    lines[3] = lines[3].replace("neutral", "smile", 1)
    (bad / "samples.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"samples.csv, line 4: kind must be one of"):
        Dataset.open(bad).samples()
    lines[3] = "0,neutral,1"
    (bad / "samples.csv").write_text("\n".join(lines) + "\n")
    with pytest.raises(UserError, match=r"line 4: expected 19 columns, found 3"):
        Dataset.open(bad).samples()


def test_value_format():
    assert format_value(12.0) == "12" and format_value(0.5) == "0.5"

"""``faceapp extract --jobs N``: chunks cut at hold boundaries, the same file for every N, resumes
that give the same file as one run."""
from __future__ import annotations

import shutil
import threading

import numpy as np
import pytest

from faceapp.data.dataset import FEATURES_DIR
from faceapp.features.extraction import extract_dataset, plan_chunks
from helpers import make_dataset

CHUNK = 6  # rows per chunk in these tests: the 24-row dataset makes 4 chunks of two 3-frame holds


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    # no blank frames, JPEG quality 55
    return make_dataset(tmp_path_factory.mktemp("jobs") / "d", rows=24, blank=(), quality=55)


@pytest.fixture
def dataset(template, tmp_path):
    dst = tmp_path / "d"
    shutil.copytree(template, dst)
    return dst


def _features(ds):
    return (ds / FEATURES_DIR / "dlib68.csv").read_bytes()


def test_chunks_cut_at_hold_boundaries_and_do_not_depend_on_the_rest():
    step = np.array([0, 0, 0, 1, 2, 2, 2, 3, 4, 4, 4, 4, 5])
    assert plan_chunks(step, 4) == [(0, 4), (4, 8), (8, 12), (12, 13)]
    assert plan_chunks(step, 6) == [(0, 7), (7, 13)]
    assert plan_chunks(step, 1) == [(0, 3), (3, 4), (4, 7), (7, 8), (8, 12), (12, 13)]
    assert plan_chunks(step, 100) == [(0, 13)]
    # a prefix is cut where the whole is (what a resumed or following extraction relies on)
    assert plan_chunks(step[:9], 4)[:2] == plan_chunks(step, 4)[:2]
    assert plan_chunks(np.array([], dtype=int)) == []


def test_jobs_1_and_2_write_the_same_bytes(dataset, tmp_path):
    other = tmp_path / "e"
    shutil.copytree(dataset, other)
    seen: list[tuple[int, int]] = []
    r1 = extract_dataset(dataset, "dlib68", progress=False, jobs=1, chunk_rows=CHUNK)
    r2 = extract_dataset(other, "dlib68", progress=False, jobs=2, chunk_rows=CHUNK,
                         on_progress=lambda d, t: seen.append((d, t)))
    assert (r1.jobs, r2.jobs, r1.chunks, r2.chunks) == (1, 2, 4, 4)
    assert r1.complete and r2.complete and r1.faces == r2.faces > 0
    assert _features(dataset) == _features(other)
    # progress counts rows of the whole dataset, summed over the workers
    assert all(t == 24 for _, t in seen) and seen[-1] == (24, 24)
    assert [d for d, _ in seen] == sorted(d for d, _ in seen)


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_resume_inside_a_chunk_gives_the_same_file(dataset, tmp_path, jobs):
    extract_dataset(dataset, "dlib68", progress=False, jobs=1, chunk_rows=CHUNK)
    full = _features(dataset)
    lines = full.split(b"\n")
    path = dataset / FEATURES_DIR / "dlib68.csv"
    path.write_bytes(b"\n".join(lines[:15]) + b"\n" + lines[15][:30])  # 14 rows + half a line: killed
    res = extract_dataset(dataset, "dlib68", progress=False, jobs=jobs, chunk_rows=CHUNK)
    assert res.rows_before == 14 and res.written == 10 and res.complete
    assert _features(dataset) == full


def test_a_stopped_parallel_run_keeps_whole_rows_in_order_and_resumes(dataset, tmp_path):
    ref = tmp_path / "ref"
    shutil.copytree(dataset, ref)
    extract_dataset(ref, "dlib68", progress=False, jobs=1, chunk_rows=CHUNK)
    stop = threading.Event()

    def progress(done: int, total: int) -> None:
        if done >= 6:
            stop.set()

    res = extract_dataset(dataset, "dlib68", progress=False, jobs=2, chunk_rows=CHUNK, on_progress=progress,
                          stop=stop)
    path = dataset / FEATURES_DIR / "dlib68.csv"
    kept = path.read_bytes()
    assert _features(ref).startswith(kept)           # a prefix of the full file, whole rows
    if res.stopped:
        res = extract_dataset(dataset, "dlib68", progress=False, jobs=1, chunk_rows=CHUNK)
    assert res.complete and _features(dataset) == _features(ref)


def test_cli_jobs(dataset, capsys):
    from faceapp.cli import main

    assert main(["extract", str(dataset), "--jobs", "2", "--quiet", "--json"]) == 0
    assert '"jobs": 1' in capsys.readouterr().out   # 24 rows are one chunk of the default size
    assert main(["extract", str(dataset), "--jobs", "0", "--quiet"]) == 2
    assert "at least 1" in capsys.readouterr().err


def test_following_a_growing_recording_then_finishing_gives_the_same_file(dataset, tmp_path):
    """What ``faceapp demo`` does: extract closed chunks while samples.csv grows, then the rest."""
    import time

    from faceapp.features.extraction import follow_recording

    ref = tmp_path / "ref"
    shutil.copytree(dataset, ref)
    extract_dataset(ref, "dlib68", progress=False, jobs=1, chunk_rows=CHUNK)
    samples = dataset / "samples.csv"
    lines = samples.read_text().splitlines(keepends=True)
    samples.write_text("".join(lines[:4]))        # header + 3 rows: the recording has just begun
    growing = threading.Event()
    growing.set()

    def record() -> None:
        for k in range(4, len(lines)):
            time.sleep(0.05)
            with open(samples, "a") as fh:
                fh.write(lines[k])
        feats = dataset / FEATURES_DIR / "dlib68.csv"
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:          # "record" until the closed chunks are written
            if feats.exists() and feats.read_bytes().count(b"\n") >= 19:
                break
            time.sleep(0.05)
        growing.clear()

    writer = threading.Thread(target=record)
    writer.start()
    rows = follow_recording(dataset, "dlib68", growing.is_set, jobs=1, chunk_rows=CHUNK, poll=0.05)
    writer.join()
    assert rows == 18                               # chunks 0-2 are closed; the last one may still grow
    res = extract_dataset(dataset, "dlib68", progress=False, jobs=2, chunk_rows=CHUNK)
    assert res.rows_before == 18 and res.complete
    assert _features(dataset) == _features(ref)


def test_an_extractor_of_grey_levels_gets_frames_decoded_to_grey(template):
    """dlib68 reads grey levels only (``reads_grey``): extraction decodes its frames straight to one
    channel, the JPEG's luma, while an extractor without the flag still gets BGR frames."""
    import cv2

    from faceapp.data.dataset import Dataset
    from faceapp.features.extraction import ChunkJob, _frame_paths, chunk_observations
    from faceapp.features.extractor import Extractor
    from faceapp.data.observation import Observation
    from faceapp_dlib.extractor import Dlib68Extractor

    class Seen(Extractor):
        def __init__(self, grey: bool):
            self.reads_grey, self.images = grey, []

        def extract(self, frame):
            self.images.append(frame.image)
            return Observation.failed(frame=frame.index, timestamp=frame.t)

    ds = Dataset.open(template)
    paths = _frame_paths(ds)
    job = ChunkJob(str(template), "seen", {}, 0, 6, 0)
    seen = {}
    for grey in (True, False):
        ex = Seen(grey)
        assert len(list(chunk_observations(job, ex, ds, paths))) == 6
        assert {im.ndim for im in ex.images} == ({2} if grey else {3})
        seen[grey] = ex.images
    np.testing.assert_array_equal(seen[True][0], cv2.imread(str(paths[0]), cv2.IMREAD_GRAYSCALE))
    # the luma is within a few grey levels of converting the colour picture
    diff = np.abs(seen[True][0].astype(int) - cv2.cvtColor(seen[False][0], cv2.COLOR_BGR2GRAY).astype(int))
    assert diff.mean() < 0.5 and diff.max() <= 8
    assert Dlib68Extractor.reads_grey

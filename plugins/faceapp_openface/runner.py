"""OpenFace 2.x: finding and running its binaries, and reading what they write.

Where the binary is looked for, in order:

1. ``OPENFACE_BIN``: the ``FeatureExtraction`` executable itself, or the folder holding it (OpenFace's
   ``build/bin``); ``FaceLandmarkImg`` is taken from the same folder;
2. ``FeatureExtraction`` on ``PATH``.

What is run (OpenFace's documented command lines; ``-2Dfp -3Dfp -pose -aus`` ask for exactly the
groups faceapp uses, so the run is faster than the default "everything")::

    FeatureExtraction -f VIDEO      -out_dir TMP -2Dfp -3Dfp -pose -aus   -> TMP/<video name>.csv
    FeatureExtraction -fdir FOLDER  -out_dir TMP -2Dfp -3Dfp -pose -aus   -> TMP/<folder name>.csv
    FaceLandmarkImg   -f IMAGE      -out_dir TMP -2Dfp -3Dfp -pose -aus   -> TMP/<image name>.csv

``FeatureExtraction`` treats a folder as one image sequence in file-name order, one row per image;
``FaceLandmarkImg`` writes one row per face found (we keep the most confident).
"""
from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from pathlib import Path
from typing import Sequence

import cv2

from faceapp.hardware.camera import Frame
from faceapp.util.errors import UserError
from faceapp.features.extractor import Extractor
from faceapp.data.featurefile import FeatureTable, read_features
from faceapp.data.observation import Observation

ENV_VAR = "OPENFACE_BIN"
VIDEO_TOOL = "FeatureExtraction"
IMAGE_TOOL = "FaceLandmarkImg"
OUTPUT_FLAGS = ("-2Dfp", "-3Dfp", "-pose", "-aus")

HOW_TO_GET = (
    "OpenFace 2.x is not installed: faceapp looks for its FeatureExtraction program in "
    f"${ENV_VAR} (the program or its folder) and on PATH.  To get it, build OpenFace 2.2 from "
    "https://github.com/TadasBaltrusaitis/OpenFace (wiki page 'Unix Installation': run "
    "./install.sh, or install OpenCV 4, dlib and OpenBLAS, then ./download_models.sh, "
    "mkdir build && cd build && cmake -D CMAKE_BUILD_TYPE=RELEASE .. && make), then "
    f"export {ENV_VAR}=/path/to/OpenFace/build/bin.  Without it you can still use OpenFace's CSV "
    "output made elsewhere: faceapp extract-file OUTPUT.csv --extractor openface, or use "
    "--extractor dlib68, which needs nothing else."
)


def find_binary(tool: str = VIDEO_TOOL) -> Path | None:
    """Path of an OpenFace program, or ``None``."""
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        p = Path(env).expanduser()
        if p.is_dir():
            cand = p / tool
            return cand if _executable(cand) else None
        if _executable(p):
            if p.name == tool:
                return p
            cand = p.parent / tool
            return cand if _executable(cand) else None
        return None
    found = shutil.which(tool)
    return Path(found) if found else None


def _executable(p: Path) -> bool:
    return p.is_file() and os.access(p, os.X_OK)


def available() -> str | None:
    """``None`` when FeatureExtraction can be run, else what is missing and how to get it."""
    if find_binary(VIDEO_TOOL) is not None:
        return None
    env = os.environ.get(ENV_VAR, "").strip()
    if env:
        return (f"{ENV_VAR}={env} does not point to an executable OpenFace {VIDEO_TOOL} (or a folder "
                f"holding one).  " + HOW_TO_GET)
    return HOW_TO_GET


def require_binary(tool: str = VIDEO_TOOL) -> Path:
    p = find_binary(tool)
    if p is None:
        msg = available() or f"OpenFace's {tool} was not found next to {find_binary(VIDEO_TOOL)}"
        raise UserError(msg)
    return p


def read_observations(path: str | Path) -> list[Observation]:
    """An OpenFace CSV as observations (see :func:`faceapp.data.featurefile.read_features`)."""
    return read_features(path).observations()


def run_tool(tool: str, input_flag: str, input_path: Path, out_dir: Path,
             timeout: float | None = None) -> Path:
    """Run an OpenFace program and return the CSV it wrote; errors become :class:`UserError`."""
    exe = require_binary(tool)
    cmd = [str(exe), input_flag, str(input_path), "-out_dir", str(out_dir), *OUTPUT_FLAGS]
    try:
        proc = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    except OSError as exc:
        raise UserError(f"cannot run {exe}: {exc}") from None
    except subprocess.TimeoutExpired:
        raise UserError(f"{tool} did not finish within {timeout:g} s on {input_path}") from None
    expected = out_dir / f"{input_path.stem if input_flag == '-f' else input_path.name}.csv"
    csvs = [expected] if expected.exists() else sorted(out_dir.glob("*.csv"))
    if proc.returncode != 0 or not csvs:
        tail = (proc.stderr or proc.stdout or "").strip().splitlines()[-5:]
        why = f"exit code {proc.returncode}" if proc.returncode else "it wrote no CSV file"
        raise UserError(f"{tool} failed on {input_path} ({why})" + (":\n  " + "\n  ".join(tail) if tail else ""))
    return csvs[0]


def extract_video(path: str | Path, timeout: float | None = None) -> FeatureTable:
    """``FeatureExtraction -f`` on a video file."""
    path = Path(path)
    require_binary(VIDEO_TOOL)
    if not path.is_file():
        raise UserError(f"video {path} does not exist")
    with tempfile.TemporaryDirectory(prefix="faceapp-openface-") as tmp:
        csv = run_tool(VIDEO_TOOL, "-f", path, Path(tmp), timeout)
        return read_features(csv)


def extract_images(paths: Sequence[str | Path], timeout: float | None = None) -> list[Observation]:
    """``FeatureExtraction -fdir`` on a list of image files, as one sequence in the given order.

    The images are linked (or copied) into a temporary folder under names that sort in that order,
    so OpenFace sees exactly these frames; the result has one observation per path.
    """
    paths = [Path(p) for p in paths]
    if not paths:
        return []
    require_binary(VIDEO_TOOL)
    with tempfile.TemporaryDirectory(prefix="faceapp-openface-") as tmp:
        seq = Path(tmp) / "frames"
        seq.mkdir()
        for i, p in enumerate(paths):
            if not p.is_file():
                raise UserError(f"frame {p} does not exist")
            dst = seq / f"{i:08d}{p.suffix.lower()}"
            try:
                os.symlink(p.resolve(), dst)
            except OSError:
                shutil.copyfile(p, dst)
        out = Path(tmp) / "out"
        out.mkdir()
        table = read_features(run_tool(VIDEO_TOOL, "-fdir", seq, out, timeout))
    obs = table.observations()
    by_frame = {int(f): o for f, o in zip(table.frame, obs)}
    result = []
    for i in range(len(paths)):
        o = by_frame.get(i + 1) or Observation.failed(frame=i)
        o.frame = i
        result.append(o)
    return result


class OpenFaceExtractor(Extractor):
    """Runs OpenFace per image (``FaceLandmarkImg``) or per batch of frames (``FeatureExtraction``).

    Creating one does not need the binary; using it does, and raises :class:`UserError` with the
    instructions of :data:`HOW_TO_GET` when it is missing.  Note that OpenFace normalises AU
    intensities per person over a whole sequence, so batch extraction (``extract_files``, used by
    ``faceapp extract``) gives better AUs than frame by frame.
    """

    name = "openface"

    def __init__(self, timeout: float | None = None):
        self.timeout = timeout

    def extract(self, frame: Frame) -> Observation:
        with tempfile.TemporaryDirectory(prefix="faceapp-openface-") as tmp:
            img = Path(tmp) / f"frame{int(frame.index):06d}.png"
            if not cv2.imwrite(str(img), frame.image):
                raise UserError(f"cannot write frame {frame.index} as an image for OpenFace")
            out = Path(tmp) / "out"
            out.mkdir()
            table = read_features(run_tool(IMAGE_TOOL, "-f", img, out, self.timeout))
        obs = [o for o in table.observations() if o.success]
        if not obs:
            return Observation.failed(frame=int(frame.index), timestamp=float(frame.t))
        best = max(obs, key=lambda o: o.confidence)
        best.frame, best.timestamp = int(frame.index), float(frame.t)
        return best

    def extract_files(self, paths: Sequence[str | Path]) -> list[Observation]:
        return extract_images(paths, self.timeout)

    def extract_video(self, path: str | Path) -> list[Observation]:
        return extract_video(path, self.timeout).observations()

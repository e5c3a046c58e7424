"""``faceapp extract`` (every frame of a dataset) and ``faceapp extract-file`` (one image, a video,
an image folder or an OpenFace CSV)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any, Sequence

import cv2
import numpy as np

from faceapp.hardware.camera import Frame
from faceapp.data.dataset import Dataset
from faceapp.util.errors import UserError
from faceapp.features.extraction import extract_dataset, extractor_kind
from faceapp.util.files import check_out_file
from faceapp.data.featurefile import GROUP_LABELS, GROUPS, FeatureTable, read_features, write_features
from faceapp.data.observation import Observation
from faceapp.util.progress import Progress
from faceapp.cli.common import load, print_json

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp", ".ppm", ".pgm"}
DEFAULT_EXTRACTOR = "dlib68"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "extract", help="extract features for every frame of a dataset (resumable)",
        description="Write DIR/features/NAME.csv (OpenFace 2.x columns), one row per samples.csv row. "
                    "Run it again after an interruption: it continues after the last written row "
                    "(rows already written are kept as they are; tracking and the neutral-face AU "
                    "baseline restart at the resume point, so later rows can differ from an "
                    "uninterrupted run by a few pixels and the AU estimates noticeably; move the "
                    "features file away and run again for bit-identical results). "
                    "dlib68's AU intensities are an estimate from landmark geometry.")
    p.add_argument("dataset", metavar="DIR", help="a dataset folder (from `faceapp record`)")
    _add_common_options(p)
    p.set_defaults(func=run_extract)

    q = sub.add_parser(
        "extract-file", help="features of one image, a video, an image folder or an OpenFace CSV",
        description="Extract features from INPUT and optionally write them as an OpenFace 2.x CSV. "
                    "An OpenFace CSV is read with --extractor openface (and written back unchanged). "
                    "dlib68's AU intensities are an estimate from landmark geometry.")
    q.add_argument("input", metavar="INPUT", help="image, video, folder of images, or OpenFace .csv")
    q.add_argument("--out", metavar="FILE", help="write the features here (OpenFace 2.x CSV)")
    q.add_argument("--force", action="store_true", help="replace FILE if it exists")
    _add_common_options(q)
    q.set_defaults(func=run_extract_file)


def _add_common_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--extractor", metavar="NAME", default=DEFAULT_EXTRACTOR,
                   help=f"feature extractor (`faceapp plugins` lists them); default {DEFAULT_EXTRACTOR}")
    p.add_argument("--json", action="store_true", help="print a machine-readable summary")
    p.add_argument("--quiet", action="store_true", help="no progress on stderr")


# -- extract DIR ------------------------------------------------------------------------------------

def run_extract(args: argparse.Namespace) -> int:
    Dataset.open(args.dataset)  # a wrong folder is reported before the plugins are loaded
    reg = load()
    try:
        result = extract_dataset(args.dataset, args.extractor, reg=reg, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f"faceapp: interrupted; run `faceapp extract {args.dataset} --extractor {args.extractor}` "
              "again to continue", file=sys.stderr)
        return 130
    for path in result.unreadable[:5]:
        print(f"faceapp: warning: could not decode {path}; wrote a row without a face", file=sys.stderr)
    if len(result.unreadable) > 5:
        print(f"faceapp: warning: {len(result.unreadable) - 5} more frames could not be decoded", file=sys.stderr)
    if result.written and not result.faces:
        print(f"faceapp: warning: {args.extractor} found no face in any of the {result.written} frames",
              file=sys.stderr)
    if args.json:
        print_json(result.to_dict())
        return 0
    if result.written == 0:
        print(f"{result.features}: already complete ({result.rows} rows); nothing to do")
        return 0
    resumed = f", continuing after row {result.rows_before}" if result.rows_before else ""
    print(f"{result.features}: wrote {result.written} rows ({result.faces} with a face){resumed}; "
          f"{result.rows_before + result.written}/{result.rows} rows done, "
          f"{1000 * result.seconds / result.written:.1f} ms/frame")
    return 0


# -- extract-file INPUT -----------------------------------------------------------------------------

def run_extract_file(args: argparse.Namespace) -> int:
    src = Path(args.input)
    if not src.exists():
        raise UserError(f"input {src} does not exist")
    out = Path(args.out) if args.out else None
    if out is not None:
        if out.exists() and out.resolve() == src.resolve():
            raise UserError(f"--out {out} is the input file; choose another name")
        check_out_file(out, args.force, example="features.csv")
    reg = load()
    reg.extractors.get(args.extractor)  # unknown names fail here, listing the known ones
    source: FeatureTable | list[Observation]
    if src.is_file() and src.suffix.lower() == ".csv":
        if args.extractor != "openface":
            raise UserError(f"{src} is a CSV file: only --extractor openface reads feature CSV files "
                            "(OpenFace 2.x output or a faceapp feature file)")
        source = read_features(src)
        kind_name, note = "csv", None
    else:
        ex = extractor_kind(args.extractor, reg).create()
        note = getattr(ex, "aus_note", None)
        source, kind_name = _extract_media(ex, src, args.quiet)
    summary = summarize(source, src, args.extractor, kind_name)
    # An extractor whose AU values are not measured the OpenFace way says so in ``aus_note``.
    summary["aus_are_estimates"] = bool(note and "aus" in summary["groups"])
    summary["aus_note"] = note if summary["aus_are_estimates"] else None
    if out is not None:
        write_features(out, source)
        summary["out"] = str(out)
    if args.json:
        print_json(summary)
        return 0
    groups = ", ".join(GROUP_LABELS[g] for g in summary["groups"]) or "none"
    print(f"{src}: {summary['frames']} frames, {summary['frames_with_face']} with a face; groups: {groups}")
    if summary["aus_are_estimates"]:
        print(f"  {note}")
    if out is not None:
        print(f"  wrote {out}")
    return 0


def _extract_media(ex: Any, src: Path, quiet: bool) -> tuple[list[Observation], str]:
    try:
        if src.is_dir():
            paths = sorted(p for p in src.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
            if not paths:
                raise UserError(f"{src} holds no images ({', '.join(sorted(IMAGE_SUFFIXES))})")
            if hasattr(ex, "extract_files"):
                return ex.extract_files(paths), "folder"
            return [_extract_image(ex, p, i) for i, p in enumerate(_progress(paths, quiet))], "folder"
        if src.suffix.lower() in IMAGE_SUFFIXES:
            return [_extract_image(ex, src, 0)], "image"
        if hasattr(ex, "extract_video"):   # an extractor with its own video reader (OpenFace)
            return ex.extract_video(src), "video"
        return _extract_video(ex, src, quiet), "video"
    finally:
        ex.close()


def _extract_image(ex: Any, path: Path, index: int) -> Observation:
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise UserError(f"cannot read image {path} (not an image OpenCV can decode)")
    if img.dtype == np.uint16:
        img = (img >> 8).astype(np.uint8)
    return ex.extract(Frame(img, t=0.0, index=index))


def _progress(items: Sequence[Path], quiet: bool):
    with Progress(total=len(items), label="extract", enabled=not quiet) as prog:
        for i, item in enumerate(items):
            yield item
            prog.set(i + 1)


def _extract_video(ex: Any, path: Path, quiet: bool) -> list[Observation]:
    cap = cv2.VideoCapture(str(path))
    if not cap.isOpened():
        cap.release()
        raise UserError(f"cannot open {path}: not an image, video or CSV file OpenCV can read")
    total = int(cap.get(cv2.CAP_PROP_FRAME_COUNT) or 0)
    fps = cap.get(cv2.CAP_PROP_FPS) or 0.0
    obs: list[Observation] = []
    try:
        with Progress(total=max(total, 1), label="extract", enabled=not quiet) as prog:
            i = 0
            while True:
                ok, img = cap.read()
                if not ok:
                    break
                t = i / fps if fps > 0 else float(cap.get(cv2.CAP_PROP_POS_MSEC) or 0.0) / 1000.0
                obs.append(ex.extract(Frame(img, t=t, index=i)))
                i += 1
                prog.set(min(i, max(total, 1)))
    finally:
        cap.release()
    if not obs:
        raise UserError(f"{path}: no frames could be read")
    return obs


def summarize(source: FeatureTable | list[Observation], src: Path, extractor: str, kind: str) -> dict[str, Any]:
    """Frames, frames with a face, and the feature groups present (with finite values)."""
    if isinstance(source, FeatureTable):
        ok = source.success
        groups = source.groups
    else:
        ok = np.array([o.success for o in source], dtype=bool)
        groups = [g for g in GROUPS if _has_group(source, g)]
    return {"input": str(src), "type": kind, "extractor": extractor, "frames": len(source),
            "frames_with_face": int(ok.sum()), "groups": groups, "out": None}


def _has_group(obs: list[Observation], group: str) -> bool:
    attr = {"pose": ("pose_t", "pose_r"), "landmarks_2d": ("landmarks_2d",), "landmarks_3d": ("landmarks_3d",),
            "aus": ("aus",)}[group]
    return any(o.success and all(np.isfinite(np.asarray(getattr(o, a), float)).all() for a in attr) for o in obs)

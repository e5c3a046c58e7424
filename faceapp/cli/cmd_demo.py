"""``faceapp demo``: the whole paper pipeline on the simulated head, the first thing to run.

1. record a random-motion dataset on the simulated head (virtual clock: the 0.25 s settles cost no
   wall time) into ``OUT/dataset``;
2. extract ``dlib68`` features from the rendered pixels (a real face detector on real images): on
   one worker process beside the recording as its chunks close, then the rest on ``--jobs``
   processes (:func:`faceapp.features.extraction.follow_recording`);
3. analyse the actuator x AU correlations into ``OUT/report``;
4. evaluate the paper's four configurations, the baseline and ours into ``OUT/report`` on ``--jobs``
   processes or the Dask cluster at ``--scheduler``, and print the table beside the paper's figures.

Each step prints its time when it ends, and the summary line repeats them.

The steps are the ``record``, ``extract``, ``analyze`` and ``evaluate`` commands run one after the
other, so the demo shows exactly what a user does with a real head.  A demo folder that already
exists is refused unless ``--force``; with ``--force`` nothing is deleted: a finished recording and
its features are reused, an interrupted one is resumed, and only the report files are rewritten.
"""
from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from pathlib import Path

from faceapp.util.cores import opencv_threads
from faceapp.util.errors import UserError
from faceapp.util.progress import format_duration
from faceapp.cli import cmd_learn
from faceapp.cli.common import load, print_json

DEFAULT_OUT = "faceapp-demo"
DEFAULT_RANDOM_FRAMES = 500
"""Random poses of the demo recording, the paper's 500: 18,000 frames, about 350 MB in all with the
default frame storage (docs/PERFORMANCE.md has the timings on the two-core machine)."""
HEAD = "simulated"
EXTRACTOR = "dlib68"
MARKER = "faceapp-demo.json"


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("demo", help="the whole paper pipeline on the simulated head (start here)",
                       description="Record a dataset on the simulated head, extract dlib68 features from "
                                   "the rendered frames, analyse the actuator x AU correlations and print "
                                   "the paper's RMSE table beside ours.")
    p.add_argument("--out", metavar="DIR", default=DEFAULT_OUT, help=f"demo folder (default ./{DEFAULT_OUT})")
    p.add_argument("--random-frames", type=int, default=DEFAULT_RANDOM_FRAMES, metavar="N",
                   help=f"random poses to record (default {DEFAULT_RANDOM_FRAMES}, as the paper; about 350 MB "
                        "in all; fewer is quicker)")
    p.add_argument("--seed", type=int, default=0, help="seed of the poses, the split and the models (0)")
    p.add_argument("--force", action="store_true",
                   help="run in an existing demo folder: reuse or resume its recording, rewrite the report")
    p.add_argument("--json", action="store_true", help="print the evaluation as JSON on stdout at the end")
    cmd_learn.add_parallel_options(p)
    p.set_defaults(func=run)


def _check_folder(out: Path, force: bool) -> None:
    if out.exists() and not out.is_dir():
        raise UserError(f"{out} is a file; give a folder for --out")
    if out.is_dir() and any(out.iterdir()) and not force:
        what = "an earlier demo" if (out / MARKER).exists() else "files"
        raise UserError(f"{out} already holds {what}; pass --force to reuse it (nothing is deleted: a "
                        f"finished recording is reused and the report rewritten) or choose another --out")


def _stage(n: int, text: str) -> None:
    print(f"\n[{n}/4] {text}", file=sys.stderr, flush=True)


def _stage_done(n: int, name: str, seconds: float) -> None:
    print(f"[{n}/4] {name} took {format_duration(seconds)}", file=sys.stderr, flush=True)


class _Follower:
    """Extraction beside the recording (:func:`faceapp.features.extraction.follow_recording`, one
    worker process): ``with follower: record``.  Leaving waits for the chunks in hand; a failure
    here only means the extract step does more."""

    def __init__(self, dataset: Path):
        import threading

        self.dataset = dataset
        self.rows = 0
        self._recording = threading.Event()
        self._thread = threading.Thread(target=self._run, name="faceapp-demo-follow", daemon=True)

    def _run(self) -> None:
        from faceapp.features.extraction import follow_recording

        try:
            self.rows = follow_recording(self.dataset, EXTRACTOR, self._recording.is_set, jobs=1)
        except Exception as exc:  # noqa: BLE001 - the extract step redoes whatever is missing
            print(f"faceapp: note: extraction beside the recording stopped ({exc}); the extract step "
                  "does the rest", file=sys.stderr)

    def __enter__(self) -> "_Follower":
        self._recording.set()
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._recording.clear()
        self._thread.join()


def run(args: argparse.Namespace) -> int:
    if not args.json:
        result = _run(args)
        if isinstance(result, int):
            return result
        ev, paths, timings, total = result
        cmd_learn.evaluation_output(ev, paths)
        print(f"demo finished in {format_duration(total)} ("
              + ", ".join(f"{k} {format_duration(v)}" for k, v in timings.items()) + ")")
        print(f"dataset: {paths['md'].parent.parent / 'dataset'}   report: {paths['md']}")
        print(f"next: `faceapp train {paths['md'].parent.parent / 'dataset'} --features appearance --model ridge "
              f"--out model.faceapp` (or --features distances for a model that takes a human face)")
        return 0
    # With --json, stdout carries the JSON alone: what the steps print goes to stderr.
    with contextlib.redirect_stdout(sys.stderr):
        result = _run(args)
    if isinstance(result, int):
        return result
    ev, paths, timings, total = result
    print_json(ev.to_dict() | {"report": {k: str(v) for k, v in paths.items()},
                               "timings_seconds": {k: round(v, 2) for k, v in timings.items()},
                               "total_seconds": round(total, 2)})
    return 0


def _run(args: argparse.Namespace):
    """The four steps; an exit code if one failed, else ``(evaluation, report paths, timings, total)``."""
    from faceapp.cli import main as cli_main
    from faceapp.data.dataset import Dataset
    from faceapp.data.record import RecordSettings, resume_conflicts
    from faceapp.learn.training import MIN_HOLDS

    if args.random_frames < MIN_HOLDS:
        raise UserError(f"--random-frames must be at least {MIN_HOLDS} to train and test nine actuators, "
                        f"got {args.random_frames}")
    jobs = cmd_learn.parallel_jobs(args)
    reg = load()
    if HEAD not in reg.heads:
        raise UserError("the simulated head is not available (plugin faceapp_head_sim did not load); "
                        "see `faceapp plugins`")
    out = Path(args.out)
    _check_folder(out, args.force)
    dataset = out / "dataset"
    report = out / "report"
    t0 = time.perf_counter()
    timings: dict[str, float] = {}
    out.mkdir(parents=True, exist_ok=True)
    (out / MARKER).write_text(json.dumps({"head": HEAD, "extractor": EXTRACTOR,
                                          "random_frames": args.random_frames, "seed": args.seed}, indent=2))

    # 1. record (or reuse / resume), with extraction following it on the core it leaves idle
    t = time.perf_counter()
    follower = _Follower(dataset)
    if dataset.exists():
        ds = Dataset.open(dataset)
        # the recording's own rule: a resumed or reused dataset keeps the protocol it was recorded with
        if resume_conflicts(RecordSettings.from_meta(ds.meta), {"random_frames": args.random_frames,
                                                                "seed": args.seed}):
            raise UserError(f"{dataset} was recorded with --random-frames {ds.protocol.get('random_frames')} "
                            f"--seed {ds.seed}, not {args.random_frames} and {args.seed}; give those or choose "
                            "another --out")
        if ds.complete:
            _stage(1, f"recording: reusing the complete recording in {dataset}")
        else:
            _stage(1, f"recording: resuming {dataset}")
            with follower, opencv_threads(1):
                code = cli_main(["record", "--out", str(dataset), "--resume"])
            if code:
                return code
    else:
        _stage(1, f"recording {args.random_frames} random poses on the simulated head into {dataset} "
                  f"(extracting {EXTRACTOR} features beside it)")
        with follower, opencv_threads(1):
            code = cli_main(["record", "--head", HEAD, "--out", str(dataset), "--random-frames",
                             str(args.random_frames), "--seed", str(args.seed), "--interp-frames", "none"])
        if code:
            return code
    timings["record"] = time.perf_counter() - t
    _stage_done(1, "record", timings["record"])
    if follower.rows:
        print(f"[1/4] {follower.rows} rows of features/{EXTRACTOR}.csv were extracted during the recording",
              file=sys.stderr, flush=True)

    # 2. extract (resumes; a no-op when complete)
    t = time.perf_counter()
    _stage(2, f"extracting {EXTRACTOR} features from the rendered frames on {jobs} process(es)")
    code = cli_main(["extract", str(dataset), "--extractor", EXTRACTOR, "--jobs", str(jobs)])
    if code:
        return code
    timings["extract"] = time.perf_counter() - t
    _stage_done(2, "extract", timings["extract"])

    # 3. analyze
    t = time.perf_counter()
    _stage(3, "correlations between actuators and AUs")
    code = cli_main(["analyze", str(dataset), "--extractor", EXTRACTOR, "--out", str(report)])
    if code:
        return code
    timings["analyze"] = time.perf_counter() - t
    _stage_done(3, "analyze", timings["analyze"])

    # 4. evaluate
    t = time.perf_counter()
    where = f"on the Dask cluster at {args.scheduler}" if args.scheduler else f"on {jobs} process(es)"
    _stage(4, f"the paper's configurations, the baseline and ours, {where}")
    ev, paths = cmd_learn.evaluate_with_progress(str(dataset), str(report), extractor=EXTRACTOR, seed=args.seed,
                                                 analysis_png="correlation.png", jobs=jobs,
                                                 scheduler=args.scheduler)
    timings["evaluate"] = time.perf_counter() - t
    _stage_done(4, "evaluate", timings["evaluate"])
    return ev, paths, timings, time.perf_counter() - t0

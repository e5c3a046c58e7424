"""``faceapp train``, ``faceapp evaluate`` and ``faceapp analyze``: learning from a recorded dataset."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any

from faceapp.cli.common import ProgressLine, load, print_json

MIRROR_FEATURES = "distances"
MIRROR_MODEL = "ridge"
"""`faceapp train`'s defaults: good for mirroring a human face (issue 13's measures, README)."""



def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train one model on a dataset and save it to a model file",
                       description="Fit a regressor from face features to the learned actuators on the "
                                   "random holds of a dataset (split by hold), report its test RMSE, and "
                                   "save the fitted pipeline with its metadata as one safe model file.")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (from `faceapp record`)")
    p.add_argument("--features", default=MIRROR_FEATURES, metavar="KIND",
                   help="feature kind (see `faceapp plugins`): aus, landmarks, distances, appearance, ... "
                        f"(default {MIRROR_FEATURES}: it transfers to a human face, so the model can mirror one; "
                        "appearance describes the head's own face and does not)")
    p.add_argument("--model", default=MIRROR_MODEL, metavar="NAME",
                   help="regressor (see `faceapp plugins`): linear, ridge, svr, mlp, gp, mean, ... "
                        f"(default {MIRROR_MODEL})")
    p.add_argument("--pca", type=int, metavar="N", help="reduce the features to N PCA dimensions first")
    p.add_argument("--out", required=True, metavar="MODEL", help="model file to write (e.g. model.faceapp)")
    _common_options(p)
    p.add_argument("--keep-all-aus", action="store_true",
                   help="with --features aus, keep AUs that no actuator moves (left out by default, "
                        "as in the paper)")
    p.add_argument("--force", action="store_true", help="replace MODEL if it exists")
    p.set_defaults(func=run_train)

    p = sub.add_parser("evaluate", help="the paper's RMSE table on a dataset, beside the paper's figures",
                       description="Fit the paper's four configurations, the mean baseline and ours on one "
                                   "split by hold; print the per-actuator RMSE table beside the paper's "
                                   "figures; write CSV, JSON, Markdown and PNG plots.")
    p.add_argument("dataset", metavar="DIR", help="dataset folder with extracted features")
    p.add_argument("--out", metavar="DIR", help="report folder (default: DIR/evaluation)")
    _common_options(p)
    add_parallel_options(p)
    p.set_defaults(func=run_evaluate)

    p = sub.add_parser("analyze", help="actuator x AU correlations: what the head can and cannot express",
                       description="Pearson correlations between actuators and AUs over the random holds; "
                                   "the AUs no actuator moves and the AU pairs too correlated to control "
                                   "apart.  Writes CSV, JSON and a PNG heatmap.")
    p.add_argument("dataset", metavar="DIR", help="dataset folder with extracted features")
    p.add_argument("--out", metavar="DIR", help="output folder (default: DIR/analysis)")
    _common_options(p, split=False)
    p.add_argument("--uncorrelated-r", type=float, metavar="R",
                   help="an AU with |r| below R for every actuator counts as unmoved (default 0.2)")
    p.add_argument("--entangled-r", type=float, metavar="R",
                   help="two AUs with |r| at least R count as inseparable (default 0.7)")
    p.set_defaults(func=run_analyze)


def _common_options(p: argparse.ArgumentParser, split: bool = True) -> None:
    """--extractor and --json, and with ``split`` the train/test split's --seed and --test-fraction."""
    p.add_argument("--extractor", metavar="NAME", help="which features/<NAME>.csv (default: the one present, "
                                                       "else dlib68)")
    if split:
        p.add_argument("--seed", type=int, default=0, help="seed of the train/test split and the models (0)")
        p.add_argument("--test-fraction", type=float, default=0.2, metavar="F",
                       help="share of random holds held out for testing (0.2)")
    p.add_argument("--json", action="store_true", help="print the results as JSON")


def add_parallel_options(p: argparse.ArgumentParser) -> None:
    """--jobs and --scheduler: where the fits run (also `faceapp demo`'s)."""
    from faceapp.util.cores import default_jobs

    p.add_argument("--jobs", type=int, default=None, metavar="N",
                   help=f"processes for the fits: the configurations and the PCA sweep, then each grid "
                        f"search's candidates (default: the number of cores, here {default_jobs()})")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="run the fits on a Dask cluster instead: the scheduler's address "
                        "(tcp://host:8786) or its scheduler file (.json); needs faceapp[cluster]")


def parallel_jobs(args: argparse.Namespace) -> int:
    from faceapp.util.cores import default_jobs
    from faceapp.util.errors import UserError

    jobs = args.jobs if args.jobs is not None else default_jobs()
    if jobs < 1:
        raise UserError(f"--jobs must be at least 1, got {jobs}")
    return jobs


# -- evaluate ----------------------------------------------------------------------------------------------

def run_evaluate(args: argparse.Namespace) -> int:
    load()
    ev, paths = evaluate_with_progress(args.dataset, args.out, extractor=args.extractor, seed=args.seed,
                                       test_fraction=args.test_fraction, jobs=parallel_jobs(args),
                                       scheduler=args.scheduler)
    if args.json:
        print_json(ev.to_dict() | {"report": {k: str(v) for k, v in paths.items()}})
        return 0
    evaluation_output(ev, paths)
    return 0


def evaluate_with_progress(dataset: str, out: str | None, extractor: str | None = None, seed: int = 0,
                           test_fraction: float = 0.2, analysis_png: str | None = None,
                           jobs: int | None = None, scheduler: str | None = None
                           ) -> tuple[Any, dict[str, Path]]:
    """:func:`faceapp.learn.jobs.evaluate_to_folder` with a progress line on stderr (also what
    ``faceapp demo`` runs); ``(Evaluation, report paths)``."""
    from faceapp.learn.jobs import evaluate_to_folder

    print(f"reading features of {dataset} ...", file=sys.stderr, flush=True)
    progress = ProgressLine("evaluating", unit="fits", interval=0.0)
    try:
        result = evaluate_to_folder(dataset, out, extractor=extractor, seed=seed, test_fraction=test_fraction,
                                    analysis_png=analysis_png, on_progress=progress, jobs=jobs,
                                    scheduler=scheduler)
    except BaseException:
        progress.close()
        raise
    progress.close(finished="done")
    assert result is not None  # only a stop event makes it None, and there is none here
    return result


def evaluation_output(ev: Any, paths: dict[str, Path]) -> None:
    from faceapp.learn.report import table_lines, verdict_lines

    print()
    print("\n".join(table_lines(ev)))
    print()
    for line in verdict_lines(ev):
        print(f"- {line}")
    print(f"- evaluated in {ev.seconds:.1f} s")
    print(f"report: {paths['md']} (also {paths['csv'].name}, {paths['json'].name}, {paths['png'].name}, "
          f"{paths['sweep_png'].name})")


# -- analyze -------------------------------------------------------------------------------------------------

def run_analyze(args: argparse.Namespace) -> int:
    from faceapp.learn.correlation import summary_lines
    from faceapp.learn.jobs import analyze_to_folder

    kw = {name: getattr(args, name) for name in ("uncorrelated_r", "entangled_r") if getattr(args, name) is not None}
    res, paths = analyze_to_folder(args.dataset, args.out, extractor=args.extractor, **kw)
    if args.json:
        print_json(res.to_dict() | {"files": {k: str(v) for k, v in paths.items()}})
        return 0
    print("\n".join(summary_lines(res)))
    print(f"matrix: {paths['csv']}  heatmap: {paths['png']}")
    return 0


# -- train ---------------------------------------------------------------------------------------------------

def run_train(args: argparse.Namespace) -> int:
    from faceapp.learn.jobs import train_to_file

    result = train_to_file(args.dataset, args.features, args.model, args.out, pca=args.pca,
                           extractor=args.extractor, seed=args.seed, test_fraction=args.test_fraction,
                           keep_all_aus=args.keep_all_aus, overwrite=args.force, reg=load())
    assert result is not None  # only a stop event makes it None, and there is none here
    out, meta = result
    if args.json:
        print_json({"model_file": str(out), **{k: v for k, v in meta.items()
                                                 if k not in ("feature_ranges", "feature_names", "head")}})
        return 0
    print(f"{args.model} on {args.features} ({meta['n_features']} features"
          + (f", PCA {args.pca}" if args.pca else "") + f"): {meta['n_train']} train / {meta['n_test']} test holds")
    if meta["excluded_features"]:
        print("left out (no actuator moves them): " + ", ".join(meta["excluded_features"]))
    for a, v in meta["test_rmse"].items():
        print(f"  {a:<20} test RMSE {v:7.2f}   (mean baseline {meta['baseline_rmse'][a]:.2f})")
    print(f"  {'mean':<20} test RMSE {meta['test_mean_rmse']:7.2f}")
    if not meta.get("transfers", True):
        print(f"note: {args.features} features describe this head's own face: the model cannot mirror a human "
              "face (`faceapp mirror` refuses it); train with --features distances for that")
    print(f"saved {out}")
    return 0

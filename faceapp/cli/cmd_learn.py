"""``faceapp train``, ``faceapp evaluate`` and ``faceapp analyze``: learning from a recorded dataset."""
from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path
from typing import Any, Callable

from faceapp.util.errors import UserError
from faceapp.cli.common import load, print_json

FEATURE_CHOICES = ("aus", "landmarks", "distances", "appearance")


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("train", help="train one model on a dataset and save it to a model file",
                       description="Fit a regressor from face features to the learned actuators on the "
                                   "random holds of a dataset (split by hold), report its test RMSE, and "
                                   "save the fitted pipeline with its metadata as one safe model file.")
    p.add_argument("dataset", metavar="DIR", help="dataset folder (from `faceapp record`)")
    p.add_argument("--features", required=True, choices=FEATURE_CHOICES, help="feature kind")
    p.add_argument("--model", required=True, metavar="NAME",
                   help="regressor (see `faceapp plugins`): linear, ridge, svr, mlp, gp, mean, ...")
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


def _step_progress(total: int, label: str, enabled: bool = True) -> tuple[Callable[[str], None], Any]:
    """A ``step(name)`` callback that advances a terminal progress line, and the progress object."""
    from faceapp.util.progress import Progress

    prog = Progress(total=total, label=label, unit="fits", interval=0.0, enabled=enabled)
    count = [0]

    def step(name: str) -> None:
        prog.label = f"{label}: {name}"
        prog.set(count[0])
        count[0] += 1

    return step, prog


# -- evaluate ----------------------------------------------------------------------------------------------

def run_evaluate(args: argparse.Namespace) -> int:
    load()
    ev, paths = evaluate_to_folder(args.dataset, args.out, extractor=args.extractor, seed=args.seed,
                                   test_fraction=args.test_fraction)
    if args.json:
        print_json(ev.to_dict() | {"report": {k: str(v) for k, v in paths.items()}})
        return 0
    evaluation_output(ev, paths)
    return 0


def evaluate_to_folder(dataset: str, out: str | None, extractor: str | None = None, seed: int = 0,
                       test_fraction: float = 0.2, analysis_png: str | None = None):
    """Evaluate a dataset with a progress line on stderr and write the report; ``(Evaluation, paths)``."""
    from faceapp.learn import evaluation

    t0 = time.perf_counter()
    print(f"reading features of {dataset} ...", file=sys.stderr, flush=True)
    data, notes = evaluation.load_data(dataset, extractor)
    step, prog = _step_progress(evaluation.n_steps(), "evaluating")
    ev = evaluation.evaluate_data(data, seed=seed, test_fraction=test_fraction, step=step)
    ev.notes[:0] = notes
    prog.label = "evaluating: done"
    prog.done = prog.total
    prog.close()
    ev.seconds = time.perf_counter() - t0
    folder = Path(out) if out else Path(dataset) / "evaluation"
    paths = evaluation.write_report(ev, folder, analysis_png=analysis_png)
    return ev, paths


def evaluation_output(ev: Any, paths: dict[str, Path]) -> None:
    from faceapp.learn import evaluation

    print()
    print("\n".join(evaluation.table_lines(ev)))
    print()
    for line in evaluation.verdict_lines(ev):
        print(f"- {line}")
    print(f"- evaluated in {ev.seconds:.1f} s")
    print(f"report: {paths['md']} (also {paths['csv'].name}, {paths['json'].name}, {paths['png'].name}, "
          f"{paths['sweep_png'].name})")


# -- analyze -------------------------------------------------------------------------------------------------

def run_analyze(args: argparse.Namespace) -> int:
    from faceapp.learn import correlation as analysis

    kw = {}
    for name in ("uncorrelated_r", "entangled_r"):
        v = getattr(args, name)
        if v is not None:
            if not 0.0 < v <= 1.0:
                raise UserError(f"--{name.replace('_', '-')} must be in (0, 1], got {v}")
            kw[name] = v
    res = analysis.analyze_dataset(args.dataset, extractor=args.extractor, **kw)
    folder = Path(args.out) if args.out else Path(args.dataset) / "analysis"
    paths = analysis.write_analysis(res, folder)
    if args.json:
        print_json(res.to_dict() | {"files": {k: str(v) for k, v in paths.items()}})
        return 0
    print("\n".join(analysis.summary_lines(res)))
    print(f"matrix: {paths['csv']}  heatmap: {paths['png']}")
    return 0


# -- train ---------------------------------------------------------------------------------------------------

def run_train(args: argparse.Namespace) -> int:
    from faceapp.learn.training import train_model
    from faceapp.learn.modelfile import check_model_out, save_model

    out = check_model_out(args.out, overwrite=args.force)  # before the (long) fit, not after it
    reg = load()
    reg.regressors.get(args.model)  # unknown names fail before the features are read
    if args.pca is not None and args.pca < 1:
        raise UserError(f"--pca must be a positive number of dimensions, got {args.pca}")
    estimator, meta = train_model(args.dataset, args.features, args.model, pca=args.pca, extractor=args.extractor,
                                  seed=args.seed, test_fraction=args.test_fraction,
                                  keep_all_aus=args.keep_all_aus, reg=reg)
    save_model(out, estimator, meta, overwrite=args.force)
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
    print(f"saved {out}")
    return 0

"""``faceapp evaluate``: the paper's RMSE table on a dataset, beside the paper's own figures, and ours.

Configurations (Heisler & Becker-Asano 2024, Table 2), all on one train/test split by hold:

=================  ==========  =======================================================================
key                features    model
=================  ==========  =======================================================================
``aus+lr``         aus         linear regression
``aus+mlp``        aus         MLP with grid search (Auflem et al. 2022; grid in ``faceapp_regressors``)
``landmarks+lr``   landmarks   PCA to 17 dimensions, linear regression
``distances+lr``   distances   PCA to 27 dimensions, linear regression
``mean``           -           predicts the training mean of each actuator (the floor)
``distances+ridge`` distances  all 2278 distances, ridge regression (penalty by leave-one-out CV on
                               the training set): our best model on landmarks, the kind of input that
                               can come from a human face when mirroring
``ours``           appearance  the face's grey-level appearance aligned by its landmarks
                               (:mod:`faceapp.learn.training`, "appearance"), ridge regression
=================  ==========  =======================================================================

Why appearance: on the simulated head the extractor's landmark error (dlib68) is about as large as
what the actuators do to the landmarks, so every landmark model levels off near the same RMSE
(linear, ridge, SVR, MLP, GP and stacked models were all tried); the pixels keep what the landmarks
lose.  The fit uses only training holds; the crop geometry comes from the neutral holds.

As in the paper, the AU configurations leave out the AUs that no actuator moves (AU10 on the
paper's head); here they are found on the *training* holds only (:mod:`faceapp.learn.correlation`), so the
test set never influences training.  The PCA sweep fits distances + LR for 3, 5, ..., 39 dimensions
(the paper's "every second value from 3 to 40") and plots test RMSE against dimensions.  Like the
paper's choice of 27 this sweep looks at the test set, so it is reported, not used to pick a model.

Outputs (``--out``): ``rmse.csv``, ``results.json``, ``report.md``, ``rmse.png``, ``pca_sweep.csv``,
``pca_sweep.png``.
"""
from __future__ import annotations

import csv
import json
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Sequence

import numpy as np

from faceapp import __version__
from faceapp.learn.correlation import saved_figure, unmoved_au_columns
from faceapp.util.errors import UserError
from faceapp.learn.training import (APPEARANCE, PAPER_KINDS, TrainingData, au_names_of, choose_extractor, common_holds,
                       fit_model, load_training_data, open_dataset, predict, read_feature_table,
                       rmse_per_actuator, split_by_hold)

SWEEP_DIMS: tuple[int, ...] = tuple(range(3, 41, 2))
"""PCA dimensions of the distances + LR sweep: 3, 5, ..., 39."""

PAPER_ACTUATORS: dict[str, int] = {
    "upper_eyelid_down": 1, "lower_eyelid_up": 4, "eyebrow_up": 5, "eyebrow_shrink": 6,
    "mouth_corner_up": 7, "mouth_corner_back": 8, "lip_shrink": 9, "lips_open": 10, "jaw_down": 11,
}
"""The paper's actuator numbers (Fig. 1) of the A-Lab layout, which the simulated head shares."""

PAPER_RMSE: dict[str, dict[int, float]] = {
    "aus+lr": {1: 43.04, 4: 49.68, 5: 58.47, 6: 49.26, 7: 38.65, 8: 64.04, 9: 67.56, 10: 59.70, 11: 22.54},
    "aus+mlp": {1: 39.74, 4: 44.40, 5: 57.10, 6: 45.12, 7: 35.44, 8: 63.11, 9: 65.31, 10: 55.84, 11: 22.49},
    "landmarks+lr": {1: 23.66, 4: 34.05, 5: 27.47, 6: 29.53, 7: 36.91, 8: 50.72, 9: 42.58, 10: 41.06,
                     11: 9.90},
    "distances+lr": {1: 20.46, 4: 33.14, 5: 21.73, 6: 23.99, 7: 29.94, 8: 39.87, 9: 29.30, 10: 33.45,
                     11: 9.26},
}
"""Heisler & Becker-Asano (2024), Table 2: test RMSE on 0-255 by actuator number."""

PAPER_MEAN_BASELINE = 73.6
"""RMSE of predicting the mean of a uniform 0-255 target (255 / sqrt(12))."""


@dataclass(frozen=True)
class Configuration:
    key: str
    label: str
    features: str
    model: str
    pca: int | None = None
    role: str = "paper"          # paper | baseline | ours
    drop_uncorrelated_aus: bool = False
    description: str = ""


CONFIGURATIONS: tuple[Configuration, ...] = (
    Configuration("aus+lr", "AUs + LR", "aus", "linear", drop_uncorrelated_aus=True),
    Configuration("aus+mlp", "AUs + MLP", "aus", "mlp", drop_uncorrelated_aus=True),
    Configuration("landmarks+lr", "Landm. + PCA17 + LR", "landmarks", "linear", 17),
    Configuration("distances+lr", "Dist. + PCA27 + LR", "distances", "linear", 27),
    Configuration("mean", "mean", "aus", "mean", role="baseline",
                  description="baseline: the training mean of each actuator"),
    Configuration("distances+ridge", "Dist. + ridge", "distances", "ridge", role="ours",
                  description="all 2278 distances, ridge regression: our best landmark-only model"),
    Configuration("ours", "ours (appearance)", "appearance", "ridge", role="ours",
                  description="grey face appearance aligned by the landmarks, hold-averaged, ridge regression"),
)


@dataclass
class ConfigResult:
    config: Configuration
    rmse: np.ndarray                 # (k,) per learned actuator
    fit_seconds: float
    n_features: int
    best_params: dict[str, Any] = field(default_factory=dict)
    excluded: list[str] = field(default_factory=list)

    @property
    def mean(self) -> float:
        return float(np.mean(self.rmse))


@dataclass
class Evaluation:
    dataset: str
    head: str
    extractor: str
    actuators: list[str]
    labels: list[str]
    n_train: int
    n_test: int
    seed: int
    test_fraction: float
    dropped_holds: int
    results: list[ConfigResult]
    sweep_dims: list[int]
    sweep_rmse: np.ndarray           # (len(sweep_dims), k)
    seconds: float = 0.0
    notes: list[str] = field(default_factory=list)   # configurations left out, and why

    def result(self, key: str) -> ConfigResult:
        for r in self.results:
            if r.config.key == key:
                return r
        raise KeyError(key)

    def paper(self, key: str) -> list[float | None]:
        """The paper's figure for each of our actuators (None where the paper has none)."""
        table = PAPER_RMSE.get(key)
        if table is None:
            return [None] * len(self.actuators)
        return [table.get(PAPER_ACTUATORS.get(a, -1)) for a in self.actuators]

    def paper_mean(self, key: str) -> float | None:
        """The paper's mean RMSE of a configuration, when it has figures and they compare."""
        ps = [p for p in self.paper(key) if p is not None]
        return float(np.mean(ps)) if ps and self.paper_comparable else None

    @property
    def paper_comparable(self) -> bool:
        """Whether the learned actuators are the paper's nine (so the paper's means compare)."""
        return sorted(self.actuators) == sorted(PAPER_ACTUATORS)

    @property
    def baseline(self) -> ConfigResult:
        return self.result("mean")

    def beats_baseline(self, key: str) -> bool:
        """Whether a configuration has a lower RMSE than the baseline on every actuator."""
        return bool(np.all(self.result(key).rmse < self.baseline.rmse))

    @property
    def best(self) -> ConfigResult:
        return min((r for r in self.results if r.config.role != "baseline"), key=lambda r: r.mean)

    @property
    def ratio_ours_to_distances(self) -> float | None:
        if not (_has(self, "ours") and _has(self, "distances+lr")):
            return None
        return self.result("ours").mean / self.result("distances+lr").mean

    def to_dict(self) -> dict[str, Any]:
        configs = {}
        for r in self.results:
            paper = self.paper(r.config.key)
            has_paper = any(p is not None for p in paper)
            paper_mean = self.paper_mean(r.config.key)
            configs[r.config.key] = {
                "label": r.config.label, "role": r.config.role, "features": r.config.features,
                "model": r.config.model, "pca": r.config.pca, "n_features": r.n_features,
                "excluded_features": r.excluded, "best_params": _jsonable(r.best_params),
                "fit_seconds": round(r.fit_seconds, 3),
                "rmse": {a: round(float(v), 4) for a, v in zip(self.actuators, r.rmse)},
                "mean_rmse": round(r.mean, 4),
                "beats_baseline_on_every_actuator": self.beats_baseline(r.config.key)
                if r.config.role != "baseline" else None,
                "paper_rmse": {a: p for a, p in zip(self.actuators, paper)} if has_paper else None,
                "paper_mean_rmse": None if paper_mean is None else round(paper_mean, 2),
            }
        return {
            "dataset": self.dataset, "head": self.head, "extractor": self.extractor,
            "app_version": __version__, "seed": self.seed, "test_fraction": self.test_fraction,
            "n_train_holds": self.n_train, "n_test_holds": self.n_test, "dropped_holds": self.dropped_holds,
            "actuators": self.actuators, "actuator_labels": self.labels,
            "configurations": configs,
            "best": self.best.config.key,
            "ours_vs_distances_pca27": None if self.ratio_ours_to_distances is None
            else round(self.ratio_ours_to_distances, 4),
            "notes": list(self.notes),
            "pca_sweep": {
                "features": "distances", "model": "linear", "dims": self.sweep_dims,
                "mean_rmse": [round(float(v), 4) for v in self.sweep_rmse.mean(axis=1)],
                "rmse": {a: [round(float(v), 4) for v in self.sweep_rmse[:, i]]
                         for i, a in enumerate(self.actuators)},
            },
            "paper_mean_baseline": PAPER_MEAN_BASELINE,
            "seconds": round(self.seconds, 2),
        }


def _jsonable(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {str(k): _jsonable(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_jsonable(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, (int, float, str, bool)) or obj is None:
        return obj
    return str(obj)


Step = Callable[[str], None]


def evaluate_data(data: dict[str, TrainingData], seed: int = 0, test_fraction: float = 0.2,
                  configurations: Sequence[Configuration] = CONFIGURATIONS,
                  sweep_dims: Sequence[int] = SWEEP_DIMS, step: Step | None = None, reg: Any = None
                  ) -> Evaluation:
    """Fit and score every configuration on one split by hold of already-loaded training data."""
    t0 = time.perf_counter()
    notes = [f"{c.label} left out: no {c.features} features" for c in configurations if c.features not in data]
    configurations = [c for c in configurations if c.features in data]
    if sweep_dims and "distances" not in data:
        notes.append("PCA sweep left out: no distances features")
        sweep_dims = ()
    if not configurations:
        raise ValueError("no configuration has its features in the training data")
    needed = sorted({c.features for c in configurations} | ({"distances"} if sweep_dims else set()))
    data = common_holds({k: data[k] for k in needed})
    first = data[needed[0]]
    train, test = split_by_hold(first.holds, test_fraction, seed)
    Y = first.Y
    limit = len(train)
    results: list[ConfigResult] = []
    uncorrelated: list[str] | None = None
    for cfg in configurations:
        d = data[cfg.features]
        excluded: list[str] = []
        if cfg.drop_uncorrelated_aus:
            if uncorrelated is None:
                uncorrelated = unmoved_au_columns(Y[train], d.X[train], d.actuators, d.feature_names)
            excluded = [n for n in d.feature_names if n in uncorrelated]
            d = d.without_features(excluded)
        X = d.X
        pca = cfg.pca if cfg.pca is None else min(cfg.pca, limit, X.shape[1])
        if step:
            step(cfg.label)
        fitted = fit_model(cfg.model, X[train], Y[train], pca=pca, seed=seed, reg=reg)
        rmse = rmse_per_actuator(Y[test], predict(fitted.estimator, X[test]))
        results.append(ConfigResult(cfg, rmse, fitted.fit_seconds, int(X.shape[1]), fitted.best_params,
                                    excluded))
    dims = [n for n in sweep_dims if n <= min(limit, data["distances"].X.shape[1])] if sweep_dims else []
    sweep = np.zeros((len(dims), Y.shape[1]))
    for i, n in enumerate(dims):
        if step:
            step(f"PCA sweep: distances + PCA{n} + LR")
        Xd = data["distances"].X
        fitted = fit_model("linear", Xd[train], Y[train], pca=n, seed=seed, reg=reg)
        sweep[i] = rmse_per_actuator(Y[test], predict(fitted.estimator, Xd[test]))
    head = first.head
    return Evaluation(
        dataset=first.source, head=head.name, extractor=first.extractor, actuators=list(first.actuators),
        labels=[head.actuator(a).label for a in first.actuators], n_train=len(train), n_test=len(test),
        seed=seed, test_fraction=test_fraction,
        dropped_holds=max(dd.dropped_holds for dd in data.values()), results=results,
        sweep_dims=list(dims), sweep_rmse=sweep, seconds=time.perf_counter() - t0, notes=notes)


def n_steps(configurations: Sequence[Configuration] = CONFIGURATIONS,
            sweep_dims: Sequence[int] = SWEEP_DIMS) -> int:
    """How many fits :func:`evaluate_data` reports through ``step`` (for a progress bar)."""
    return len(configurations) + len(sweep_dims)


def load_data(path: str | Path, extractor: str | None = None) -> tuple[dict[str, TrainingData], list[str]]:
    """Every feature kind of a dataset (the feature file is read once) and notes on what is missing.

    Without frames (say, a dataset of OpenFace CSVs only) the appearance features cannot be built:
    the paper's configurations are still evaluated and the note says why ours is not.
    """
    ds = open_dataset(path)
    extractor = choose_extractor(ds, extractor)
    table = read_feature_table(ds, extractor)
    data = load_training_data(path, kinds=PAPER_KINDS, extractor=extractor, ds=ds, table=table)
    notes = []
    try:
        data.update(load_training_data(path, kinds=(APPEARANCE,), extractor=extractor, ds=ds, table=table))
    except UserError as exc:
        notes.append(f"appearance features unavailable: {exc}")
    return data, notes


def evaluate_dataset(path: str | Path, extractor: str | None = None, seed: int = 0,
                     test_fraction: float = 0.2, step: Step | None = None) -> Evaluation:
    """Load a dataset's features and evaluate every configuration."""
    t0 = time.perf_counter()
    data, notes = load_data(path, extractor)
    ev = evaluate_data(data, seed=seed, test_fraction=test_fraction, step=step)
    ev.notes[:0] = notes
    ev.seconds = time.perf_counter() - t0
    return ev


# -- the table -----------------------------------------------------------------------------------------

PAPER_KEYS = ("aus+lr", "aus+mlp", "landmarks+lr", "distances+lr")


def table_lines(ev: Evaluation) -> list[str]:
    """The per-actuator RMSE table in the paper's layout (Table 2), with the paper's figures beside
    ours, then the baseline and our configuration."""
    keys = [k for k in PAPER_KEYS if _has(ev, k)]
    extra = [r.config.key for r in ev.results if r.config.key not in PAPER_KEYS]
    name_w = max(12, *(len(lbl) for lbl in ev.labels))
    widths = {k: max(17, len(ev.result(k).config.label)) for k in keys}
    widths.update({k: max(9, len(ev.result(k).config.label)) for k in extra})
    paper = {k: ev.paper(k) for k in keys}

    def row(name: str, here: dict[str, float], theirs: dict[str, str]) -> str:
        line = f"{name:<{name_w}}"
        for k in keys:
            line += " | " + f"{here[k]:8.2f} {theirs[k]:>8}".rjust(widths[k])
        for k in extra:
            line += f" | {here[k]:>{widths[k]}.2f}"
        return line

    head1 = f"{'Act.':<{name_w}}" + "".join(f" | {ev.result(k).config.label:^{widths[k]}}" for k in keys + extra)
    head2 = " " * name_w + "".join(" | " + f"{'here':>8} {'paper':>8}".rjust(widths[k]) for k in keys) \
        + "".join(f" | {'here':>{widths[k]}}" for k in extra)
    lines = [head1, head2, "-" * len(head1)]
    for i, lbl in enumerate(ev.labels):
        lines.append(row(lbl, {k: ev.result(k).rmse[i] for k in keys + extra},
                         {k: _fmt_paper(paper[k][i], "-") for k in keys}))
    lines.append("-" * len(head1))
    means = {k: _fmt_paper(ev.paper_mean(k), "-") for k in keys}
    lines.append(row("mean", {k: ev.result(k).mean for k in keys + extra}, means))
    return lines


def _fmt_paper(value: float | None, missing: str) -> str:
    return missing if value is None else f"{value:.2f}"


def _has(ev: Evaluation, key: str) -> bool:
    try:
        ev.result(key)
        return True
    except KeyError:
        return False


def verdict_lines(ev: Evaluation) -> list[str]:
    """The checks an operator looks for under the table."""
    out = [f"{ev.n_train} train / {ev.n_test} test holds (split by hold, seed {ev.seed}); "
           f"features: {ev.extractor}; test RMSE in actuator units"]
    out += [f"{r.config.label} = {r.config.description}" for r in ev.results if r.config.description]
    if ev.dropped_holds:
        out.append(f"{ev.dropped_holds} random hold(s) without a detected face were left out")
    losers = [r.config.label for r in ev.results if r.config.role != "baseline" and not ev.beats_baseline(r.config.key)]
    if losers:
        out.append("does NOT beat the mean baseline on every actuator: " + ", ".join(losers))
    else:
        out.append(f"every configuration beats the mean baseline ({ev.baseline.mean:.2f}) on every actuator")
    if ev.ratio_ours_to_distances is not None:
        o, d = ev.result("ours"), ev.result("distances+lr")
        out.append(f"ours {o.mean:.2f} vs distances + PCA27 + LR {d.mean:.2f}: "
                   f"{100 * ev.ratio_ours_to_distances:.0f}% of its mean RMSE")
    out += ev.notes
    excl = next((r.excluded for r in ev.results if r.excluded), [])
    if excl:
        out.append("AUs left out of the AU models (no actuator moves them on the training holds): "
                   + ", ".join(au_names_of(excl)))
    if ev.sweep_dims:
        m = ev.sweep_rmse.mean(axis=1)
        j = int(np.argmin(m))
        out.append(f"PCA sweep (distances + LR): best {m[j]:.2f} at {ev.sweep_dims[j]} dims; "
                   + ", ".join(f"{n}: {v:.1f}" for n, v in zip(ev.sweep_dims, m) if n in (3, 9, 17, 27, 39)))
    return out


# -- files ---------------------------------------------------------------------------------------------

def write_report(ev: Evaluation, out: str | Path, analysis_png: str | None = None) -> dict[str, Path]:
    """CSV, JSON, Markdown and PNG plots of an evaluation in ``out``."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UserError(f"cannot create output folder {out}: {exc}") from None
    paths = {"csv": out / "rmse.csv", "json": out / "results.json", "md": out / "report.md",
             "png": out / "rmse.png", "sweep_csv": out / "pca_sweep.csv", "sweep_png": out / "pca_sweep.png"}
    with open(paths["csv"], "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        cols = []
        for r in ev.results:
            cols.append(r.config.key)
            if r.config.key in PAPER_RMSE:
                cols.append(f"{r.config.key} (paper)")
        w.writerow(["actuator", "label", *cols])
        for i, (a, lbl) in enumerate(zip(ev.actuators, ev.labels)):
            row: list[Any] = [a, lbl]
            for r in ev.results:
                row.append(f"{r.rmse[i]:.4f}")
                if r.config.key in PAPER_RMSE:
                    row.append(_fmt_paper(ev.paper(r.config.key)[i], ""))
            w.writerow(row)
        row = ["mean", "mean"]
        for r in ev.results:
            row.append(f"{r.mean:.4f}")
            if r.config.key in PAPER_RMSE:
                row.append(_fmt_paper(ev.paper_mean(r.config.key), ""))
        w.writerow(row)
    with open(paths["sweep_csv"], "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["dims", "mean", *ev.actuators])
        for n, row in zip(ev.sweep_dims, ev.sweep_rmse):
            w.writerow([n, f"{row.mean():.4f}", *(f"{v:.4f}" for v in row)])
    paths["json"].write_text(json.dumps(ev.to_dict(), indent=2) + "\n", encoding="utf-8")
    paths["md"].write_text(markdown(ev, analysis_png), encoding="utf-8")
    plot_rmse(ev, paths["png"])
    plot_sweep(ev, paths["sweep_png"])
    return paths


def markdown(ev: Evaluation, analysis_png: str | None = None) -> str:
    keys = [k for k in PAPER_KEYS if _has(ev, k)]
    extra = [r for r in ev.results if r.config.key not in PAPER_KEYS]
    hdr = ["Act."]
    for k in keys:
        hdr += [ev.result(k).config.label, "paper"]
    hdr += [r.config.label for r in extra]
    lines = [f"# Evaluation of `{ev.dataset}`", "",
             f"Head `{ev.head}`, features `{ev.extractor}`, {ev.n_train} train / {ev.n_test} test random holds "
             f"(split by hold, seed {ev.seed}). Test RMSE per actuator; \"paper\" is Heisler & "
             f"Becker-Asano (2024), Table 2, on the real A-Lab head.", "",
             "| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
    for i, lbl in enumerate(ev.labels):
        cells = [lbl]
        for k in keys:
            cells += [f"{ev.result(k).rmse[i]:.2f}", _fmt_paper(ev.paper(k)[i], "-")]
        cells += [f"{r.rmse[i]:.2f}" for r in extra]
        lines.append("| " + " | ".join(cells) + " |")
    cells = ["**mean**"]
    for k in keys:
        cells += [f"**{ev.result(k).mean:.2f}**", _fmt_paper(ev.paper_mean(k), "-")]
    cells += [f"**{r.mean:.2f}**" for r in extra]
    lines.append("| " + " | ".join(cells) + " |")
    lines += ["", *[f"- {v}" for v in verdict_lines(ev)], ""]
    lines.append("Models:")
    lines += [f"- {r.config.label}: {r.n_features} inputs, fit {r.fit_seconds:.1f} s"
              + (f", chosen {_jsonable(r.best_params)}" if r.best_params else "") for r in ev.results]
    lines += ["", "![RMSE per actuator](rmse.png)", "", "![PCA sweep](pca_sweep.png)", ""]
    if analysis_png:
        lines += [f"![Actuator x AU correlations]({analysis_png})", ""]
    return "\n".join(lines)


def plot_rmse(ev: Evaluation, path: Path) -> Path:
    """Grouped bars: test RMSE per actuator and configuration, the paper's figures as markers."""
    k = len(ev.actuators)
    n = len(ev.results)
    with saved_figure(path, (max(8.0, 1.1 * k + 2), 4.5)) as (fig, ax):
        width = 0.8 / n
        x = np.arange(k)
        for j, r in enumerate(ev.results):
            pos = x - 0.4 + width * (j + 0.5)
            ax.bar(pos, r.rmse, width, label=f"{r.config.label} ({r.mean:.1f})")
            paper = ev.paper(r.config.key)
            pts = [(p_x, p) for p_x, p in zip(pos, paper) if p is not None]
            if pts:
                ax.plot([p[0] for p in pts], [p[1] for p in pts], "k_", markersize=8,
                        label="paper (Table 2)" if j == 0 else None)
        ax.set_xticks(x, ev.labels, rotation=30, ha="right", fontsize=8)
        ax.set_ylabel("test RMSE")
        ax.set_title(f"Test RMSE per actuator ({ev.extractor}, {ev.n_test} test holds)", fontsize=10)
        ax.legend(fontsize=7, ncol=2)
    return path


def plot_sweep(ev: Evaluation, path: Path) -> Path:
    """Test RMSE of distances + PCA + LR against the number of PCA dimensions."""
    with saved_figure(path, (7, 4.2)) as (fig, ax):
        if ev.sweep_dims:
            for i, lbl in enumerate(ev.labels):
                ax.plot(ev.sweep_dims, ev.sweep_rmse[:, i], lw=0.8, alpha=0.5, label=lbl)
            ax.plot(ev.sweep_dims, ev.sweep_rmse.mean(axis=1), "k-o", lw=2, ms=3, label="mean")
        ax.axvline(27, color="grey", ls="--", lw=1)
        ax.text(27.3, ax.get_ylim()[1] * 0.95, "paper: 27", fontsize=8, color="grey", va="top")
        ax.set_xlabel("PCA dimensions")
        ax.set_ylabel("test RMSE")
        ax.set_title("Distances + PCA + LR: RMSE against dimensions", fontsize=10)
        ax.legend(fontsize=6, ncol=2)
    return path

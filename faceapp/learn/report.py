"""The report of an evaluation: the per-actuator RMSE table beside the paper's figures, the checks
an operator looks for under it, and the files (CSV, JSON, Markdown, PNG plots).

What is evaluated and how is :mod:`faceapp.learn.evaluation`; the paper's figures are
:mod:`faceapp.learn.paper`.
"""
from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from faceapp.learn.correlation_stats import au_names_of
from faceapp.learn.evaluation import Evaluation, jsonable
from faceapp.learn.paper import PAPER_KEYS, PAPER_RMSE
from faceapp.learn.plotting import saved_figure
from faceapp.util.errors import UserError


# -- the table -----------------------------------------------------------------------------------------

def table_lines(ev: Evaluation) -> list[str]:
    """The per-actuator RMSE table in the paper's layout (Table 2), with the paper's figures beside
    ours, then the baseline and our configuration."""
    keys = [k for k in PAPER_KEYS if ev.has(k)]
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
    """CSV, JSON, Markdown and PNG plots of an evaluation in ``out`` (created if need be); returns
    the files by role: ``csv`` (rmse.csv), ``json`` (results.json), ``md`` (report.md), ``png``
    (rmse.png), ``sweep_csv`` (pca_sweep.csv), ``sweep_png`` (pca_sweep.png)."""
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
    """``report.md``: the table with the paper's figures, the verdicts, the models and the plots
    (``analysis_png``: a correlation heatmap beside the report to show as well)."""
    keys = [k for k in PAPER_KEYS if ev.has(k)]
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
              + (f", chosen {jsonable(r.best_params)}" if r.best_params else "") for r in ev.results]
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

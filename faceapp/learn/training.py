"""Training data from a dataset, the train/test split, and fitting regressors.

The paper's protocol (Auflem et al. 2022, kept by Heisler & Becker-Asano 2024):

- only the **random** holds are samples; neutral holds and interpolation frames are left out;
- each hold is **one sample**: its frames' feature vectors are averaged (frames without a face are
  skipped; a hold with no face at all is dropped and counted);
- the target is the commanded value of every ``learn = true`` actuator, in channel order;
- train and test are split **by hold**, with a seed, so frames of one pose never land on both sides
  (:func:`split_by_hold` works on any per-row group label, hold-averaged or not).

Fitting goes through the regressor registry (``faceapp_regressors`` hook), so a plugin's model is
trained exactly like a built-in one.
"""
from __future__ import annotations

import math
import time
import warnings
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from faceapp import __version__
from faceapp.features import kinds as feat
from faceapp.data.dataset import Dataset
from faceapp.util.errors import UserError
from faceapp.data.featurefile import FeatureTable, read_features
from faceapp.hardware.head import Head

APPEARANCE = "appearance"
FEATURE_KINDS: tuple[str, ...] = (*feat.FEATURE_KINDS, APPEARANCE)
"""The paper's three kinds (:mod:`faceapp.features.kinds`) and ours, ``appearance`` (see below)."""
PAPER_KINDS: tuple[str, ...] = tuple(feat.FEATURE_KINDS)
MIN_HOLDS = 30
"""Fewer usable random holds than this cannot train nine actuators and test them (and leave the MLP
grid search too few samples per fold for its early-stopping split)."""

PREFERRED_EXTRACTORS = ("dlib68", "openface", "sim")
"""Which feature file to use when a dataset has several and none is named."""


@dataclass
class TrainingData:
    """One sample per random hold: features ``X``, commanded values ``Y``, and where they came from."""

    X: np.ndarray                 # (n, d) hold-averaged features
    Y: np.ndarray                 # (n, k) commanded values of the learned actuators
    holds: np.ndarray             # (n,) the hold's schedule step (its identity)
    actuators: list[str]          # names of Y's columns (learned actuators, channel order)
    feature_kind: str
    feature_names: list[str]      # names of X's columns
    extractor: str
    head: Head
    source: str                   # the dataset folder
    dropped_holds: int = 0        # random holds without any frame with a face
    frames_per_hold: np.ndarray | None = None  # (n,) frames with a face behind each mean
    params: dict[str, Any] | None = None       # kind-specific settings a model must keep (appearance)

    def __len__(self) -> int:
        return int(self.X.shape[0])

    def subset(self, rows: np.ndarray) -> "TrainingData":
        """The same data restricted to some samples (e.g. holds usable by every feature kind)."""
        rows = np.asarray(rows)
        return replace(self, X=self.X[rows], Y=self.Y[rows], holds=self.holds[rows],
                       frames_per_hold=None if self.frames_per_hold is None else self.frames_per_hold[rows])

    def without_features(self, names: Sequence[str]) -> "TrainingData":
        """The same data without some feature columns (e.g. AUs no actuator moves)."""
        drop = set(names)
        keep = [i for i, n in enumerate(self.feature_names) if n not in drop]
        return replace(self, X=self.X[:, keep], feature_names=[self.feature_names[i] for i in keep])


def choose_extractor(ds: Dataset, extractor: str | None = None) -> str:
    """The extractor whose features to use: the one asked for (which must exist), else the only
    one present, else the first of :data:`PREFERRED_EXTRACTORS` present."""
    have = ds.feature_extractors()
    if extractor:
        if extractor not in have:
            hint = f"features present: {', '.join(have)}" if have else "no features extracted yet"
            raise UserError(f"{ds.features_path(extractor)} does not exist ({hint}); run "
                            f"`faceapp extract {ds.path} --extractor {extractor}` first")
        return extractor
    if not have:
        raise UserError(f"{ds.path} has no features yet; run `faceapp extract {ds.path} --extractor dlib68` first")
    if len(have) == 1:
        return have[0]
    for name in PREFERRED_EXTRACTORS:
        if name in have:
            return name
    return have[0]


def open_dataset(path: str | Path) -> Dataset:
    ds = Dataset.open(path)
    if not ds.head.learned_names:
        raise UserError(f"{ds.path}: head {ds.head.name!r} has no actuator with learn = true; nothing to learn")
    return ds


def read_feature_table(ds: Dataset, extractor: str) -> FeatureTable:
    """The dataset's feature file, checked to have one row per ``samples.csv`` row."""
    table = read_features(ds.features_path(extractor))
    n = len(ds.samples())
    if len(table) != n:
        raise UserError(f"{ds.features_path(extractor)} has {len(table)} rows but samples.csv has {n}; "
                        f"the extraction is incomplete: run `faceapp extract {ds.path} --extractor "
                        f"{extractor}` again (it resumes)")
    return table


def load_training_data(path: str | Path, kinds: Sequence[str] = PAPER_KINDS, extractor: str | None = None,
                       ds: Dataset | None = None, table: FeatureTable | None = None
                       ) -> dict[str, TrainingData]:
    """Hold-averaged training data of each feature kind in ``kinds`` (by default the paper's three;
    ``appearance`` also reads the frames); the feature file is read once.

    Each kind keeps only its own usable holds; use :func:`common_holds` to line several kinds up on
    the same samples.
    """
    ds = ds or open_dataset(path)
    extractor = choose_extractor(ds, extractor)
    table = table if table is not None else read_feature_table(ds, extractor)
    holds = ds.holds(kinds=("random",))
    if not holds:
        raise UserError(f"{ds.path}: no random holds in samples.csv; record with `faceapp record` first")
    head = ds.head
    learned = [head.index(n) for n in head.learned_names]
    rows = np.concatenate([h.rows for h in holds])
    sub = table.rows(rows)
    offsets = np.cumsum([0] + [len(h.rows) for h in holds])
    local = [np.arange(offsets[i], offsets[i + 1]) for i in range(len(holds))]
    Y_all = np.array([h.values[learned] for h in holds], dtype=float)
    steps = np.array([h.step for h in holds], dtype=np.int64)
    out: dict[str, TrainingData] = {}
    for kind in kinds:
        params = None
        if kind == APPEARANCE:
            spec = appearance_spec(table, ds)
            frames = appearance_frames(ds, rows, sub, spec)
            names = [f"px_{i}" for i in range(spec.size * spec.size)]
            params = spec.to_dict()
        elif kind in feat.FEATURE_KINDS:
            frames = feat.build(kind, sub)
            names = feat.feature_names(kind)
        else:
            raise UserError(f"unknown feature kind {kind!r}; known: {', '.join(FEATURE_KINDS)}")
        means, counts = feat.hold_average(frames, local)
        ok = counts > 0
        if int(ok.sum()) < MIN_HOLDS:
            raise UserError(f"{ds.features_path(extractor)}: only {int(ok.sum())} of {len(holds)} random holds "
                            f"have a detected face; at least {MIN_HOLDS} are needed to learn")
        out[kind] = TrainingData(means[ok], Y_all[ok], steps[ok], list(head.learned_names), kind,
                                 names, extractor, head, str(ds.path),
                                 dropped_holds=int((~ok).sum()), frames_per_hold=counts[ok], params=params)
    return out


# -- appearance: our feature kind -------------------------------------------------------------------
#
# The landmark features carry the extractor's error: on the simulated head dlib68's hold-averaged
# landmarks are off by about as much as the actuators move them (a bias that depends on the image,
# so averaging frames does not remove it), which is why every landmark model levels off near the
# same RMSE.  The pixels themselves hold far more: this kind is the face's grey-level appearance,
# the way OpenFace estimates AUs (appearance on a face aligned by its landmarks), but regressed on
# the actuators directly.  Each frame is decoded at half resolution, warped by the similarity
# transform that puts the rigid landmarks (eye corners, nose, temples: ``APPEARANCE_ANCHORS``)
# where they sit in the dataset's mean neutral face, cropped to ``APPEARANCE_SIZE`` squared pixels
# and normalised to zero mean and unit variance (robust to exposure changes); the frames of a hold
# are averaged like the other kinds.  It needs the frames and 2D landmarks, and it describes this
# head's own face: it is the best model of the head, not a representation that transfers to a human
# face (for mirroring a person, use the landmark kinds).

APPEARANCE_SIZE = 48
APPEARANCE_ANCHORS: tuple[int, ...] = (0, 16, 27, 28, 29, 30, 31, 33, 35, 36, 39, 42, 45)
APPEARANCE_SCALE = 2
"""Frames are decoded at 1/2 resolution (a 640x480 frame: the face about 130 px wide)."""
APPEARANCE_PAD = (0.08, 0.22, 0.08, 0.06)
"""Crop margins around the neutral landmarks' box (left, top, right, bottom; fractions of the box
size): more at the top, where raised brows go."""


@dataclass(frozen=True)
class AppearanceSpec:
    """Where the rigid landmarks go in the crop: fixed per dataset, stored in the model file."""

    size: int
    anchors: tuple[int, ...]
    target: np.ndarray   # (len(anchors), 2) positions in the crop
    scale: int = APPEARANCE_SCALE

    def to_dict(self) -> dict[str, Any]:
        return {"size": self.size, "anchors": list(self.anchors), "target": self.target.round(4).tolist(),
                "scale": self.scale}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "AppearanceSpec":
        return cls(int(d["size"]), tuple(int(a) for a in d["anchors"]), np.asarray(d["target"], dtype=float),
                   int(d.get("scale", APPEARANCE_SCALE)))


def appearance_spec(table: FeatureTable, ds: Dataset, size: int = APPEARANCE_SIZE) -> AppearanceSpec:
    """The crop geometry from the mean 2D landmarks of the neutral holds (neither train nor test;
    the random holds are used only if a dataset has no neutral hold with a face)."""
    table.require("landmarks_2d", why="the appearance features are aligned by 2D landmarks")
    l2 = table.landmarks_2d
    ok = table.success & np.isfinite(l2).all(axis=(1, 2))
    neutral = np.concatenate([h.rows for h in ds.holds(kinds=("neutral",))] or [np.zeros(0, np.int64)])
    rows = neutral[ok[neutral]] if neutral.size else neutral
    if rows.size == 0:
        rows = np.flatnonzero(ok)
    if rows.size == 0:
        raise UserError(f"{ds.path}: no frame with a face to align the appearance features by")
    ref = l2[rows].mean(axis=0)
    lo, hi = ref.min(axis=0), ref.max(axis=0)
    w, h = hi - lo
    pl, pt, pr, pb = APPEARANCE_PAD
    x0, y0, x1, y1 = lo[0] - pl * w, lo[1] - pt * h, hi[0] + pr * w, hi[1] + pb * h
    side = max(x1 - x0, y1 - y0)
    origin = np.array([(x0 + x1 - side) / 2, (y0 + y1 - side) / 2])
    target = (ref[list(APPEARANCE_ANCHORS)] - origin) * (size / side)
    return AppearanceSpec(size, APPEARANCE_ANCHORS, target)


def similarity(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """The 2x3 least-squares similarity transform (rotation, scale, shift) taking ``src`` to ``dst``
    (Umeyama 1991); deterministic, unlike a RANSAC fit."""
    mu_s, mu_d = src.mean(axis=0), dst.mean(axis=0)
    a, b = src - mu_s, dst - mu_d
    u, sv, vt = np.linalg.svd(b.T @ a / len(src))
    d = np.diag([1.0, np.sign(np.linalg.det(u @ vt)) or 1.0])
    rot = u @ d @ vt
    scale = float(np.trace(np.diag(sv) @ d) / max((a ** 2).sum() / len(src), 1e-12))
    m = np.empty((2, 3))
    m[:, :2] = scale * rot
    m[:, 2] = mu_d - scale * rot @ mu_s
    return m


def appearance_vector(gray: np.ndarray, landmarks_2d: np.ndarray, spec: AppearanceSpec) -> np.ndarray:
    """One frame's appearance features.  ``gray`` is the frame in grey at ``1/spec.scale`` of the
    resolution the landmarks are in (see :func:`appearance_gray`); NaN when there are no landmarks."""
    import cv2

    lm = np.asarray(landmarks_2d, dtype=float)
    if gray is None or not np.isfinite(lm).all():
        return np.full(spec.size * spec.size, np.nan)
    m = similarity(lm[list(spec.anchors)] / spec.scale, spec.target)
    crop = cv2.warpAffine(gray, m, (spec.size, spec.size), flags=cv2.INTER_LINEAR,
                          borderMode=cv2.BORDER_REPLICATE).astype(np.float64).ravel()
    return (crop - crop.mean()) / (crop.std() + 1e-6)


def appearance_gray(image: np.ndarray, scale: int = APPEARANCE_SCALE) -> np.ndarray:
    """A live BGR (or grey) frame reduced the way dataset frames are decoded for appearance."""
    import cv2

    gray = cv2.cvtColor(image, cv2.COLOR_BGR2GRAY) if image.ndim == 3 else image
    h, w = gray.shape[:2]
    return cv2.resize(gray, (w // scale, h // scale), interpolation=cv2.INTER_AREA)


def appearance_frames(ds: Dataset, rows: np.ndarray, sub: FeatureTable, spec: AppearanceSpec) -> np.ndarray:
    """Appearance features of the given ``samples.csv`` rows (``sub`` holds their feature rows).

    JPEG frames are decoded straight at half size (``IMREAD_REDUCED_GRAYSCALE_2``), two at a time
    (OpenCV releases the GIL).  A missing frame file is an error: the dataset is incomplete.
    """
    import cv2

    flag = {1: cv2.IMREAD_GRAYSCALE, 2: cv2.IMREAD_REDUCED_GRAYSCALE_2, 4: cv2.IMREAD_REDUCED_GRAYSCALE_4,
            8: cv2.IMREAD_REDUCED_GRAYSCALE_8}[spec.scale]
    names = ds.samples().frame
    l2 = sub.landmarks_2d
    ok = sub.success

    def one(i: int) -> np.ndarray:
        if not ok[i]:
            return np.full(spec.size * spec.size, np.nan)
        path = ds.frame_path(str(names[rows[i]]))
        if not path.is_file():
            raise UserError(f"frame file {path} is missing; the appearance features need the dataset's frames")
        return appearance_vector(cv2.imread(str(path), flag), l2[i], spec)

    with ThreadPoolExecutor(max_workers=2) as pool:
        return np.array(list(pool.map(one, range(len(rows)))), dtype=np.float64).reshape(len(rows), -1)


def common_holds(data: dict[str, TrainingData]) -> dict[str, TrainingData]:
    """Every kind restricted to the holds all kinds have, in the same order, so one split and one
    test set serve every configuration."""
    shared = None
    for d in data.values():
        shared = set(d.holds.tolist()) if shared is None else shared & set(d.holds.tolist())
    keep = np.array(sorted(shared or ()), dtype=np.int64)
    out = {}
    for kind, d in data.items():
        pos = {h: i for i, h in enumerate(d.holds.tolist())}
        out[kind] = d.subset(np.array([pos[h] for h in keep], dtype=np.int64))
    return out


def split_by_hold(groups: np.ndarray | Sequence[int], test_fraction: float = 0.2, seed: int = 0
                  ) -> tuple[np.ndarray, np.ndarray]:
    """Row indices ``(train, test)`` such that all rows of one group (hold) are on one side.

    The groups are shuffled with ``seed`` and the first ``ceil(test_fraction * n_groups)`` form the
    test set; rows keep their original order within each side.
    """
    if not 0.0 < test_fraction < 1.0:
        raise UserError(f"--test-fraction must be between 0 and 1 (exclusive), got {test_fraction}")
    g = np.asarray(groups)
    uniq = np.unique(g)
    if uniq.size < 2:
        raise UserError(f"need at least 2 holds to split into train and test, got {uniq.size}")
    rng = np.random.default_rng(seed)
    perm = rng.permutation(uniq)
    n_test = min(uniq.size - 1, max(1, math.ceil(test_fraction * uniq.size)))
    test_mask = np.isin(g, perm[:n_test])
    return np.flatnonzero(~test_mask), np.flatnonzero(test_mask)


def rmse_per_actuator(y_true: np.ndarray, y_pred: np.ndarray) -> np.ndarray:
    """Root-mean-square error of each output column."""
    t = np.asarray(y_true, dtype=float)
    p = np.asarray(y_pred, dtype=float)
    if t.shape != p.shape:
        raise ValueError(f"shapes differ: {t.shape} vs {p.shape}")
    return np.sqrt(np.mean((t - p) ** 2, axis=0))


@dataclass
class Fitted:
    """A fitted estimator ready to save, and what the search chose."""

    estimator: Any
    best_params: dict[str, Any]
    fit_seconds: float


def build_model(model: str, pca: int | None = None, seed: int = 0, reg: Any = None) -> Any:
    """An unfitted estimator of a registered regressor kind."""
    if reg is None:
        from faceapp.plugins import registries

        reg = registries()
    kind = reg.regressors.get(model)
    return kind.build(pca=pca, seed=seed)


def fit_model(model: str, X: np.ndarray, Y: np.ndarray, pca: int | None = None, seed: int = 0,
              reg: Any = None) -> Fitted:
    """Fit a registered regressor kind on ``X -> Y``.

    A grid search is replaced by its refitted best estimator (what gets saved and used) and its
    chosen parameters are returned.  Convergence warnings from the optimisers are silenced: an MLP
    stopped at its epoch budget, or a GP length scale at its bound (an input the model found
    irrelevant), is expected and the test RMSE is the judge.

    BLAS runs single-threaded here (grid searches still use two processes): these matrices are
    small, and on two busy cores OpenBLAS's threads wait on each other; measured on this machine
    under load, the SVD of a 400 x 2278 matrix took 0.13 s on one thread and 0.65-3.6 s on two.
    """
    from sklearn.exceptions import ConvergenceWarning
    from threadpoolctl import threadpool_limits

    X = np.asarray(X, dtype=float)
    Y = np.asarray(Y, dtype=float)
    if pca is not None:
        limit = min(X.shape[0], X.shape[1])
        if pca < 1 or pca > limit:
            raise UserError(f"--pca {pca}: must be between 1 and {limit} (the number of features or "
                            f"training samples, whichever is smaller)")
    est = build_model(model, pca=pca, seed=seed, reg=reg)
    t0 = time.perf_counter()
    with warnings.catch_warnings(), threadpool_limits(limits=1, user_api="blas"):
        warnings.simplefilter("ignore", category=ConvergenceWarning)
        warnings.filterwarnings("ignore", message=".*lbfgs failed to converge.*")
        est.fit(X, Y)
    seconds = time.perf_counter() - t0
    best = dict(getattr(est, "best_params_", {}) or {})
    if hasattr(est, "best_estimator_"):
        est = est.best_estimator_
    return Fitted(est, best, seconds)


def predict(estimator: Any, X: np.ndarray) -> np.ndarray:
    """Predictions as a 2-D ``(n, k)`` array whatever the estimator returns."""
    y = np.asarray(estimator.predict(np.asarray(X, dtype=float)), dtype=float)
    return y.reshape(y.shape[0], -1)


def au_names_of(columns: Sequence[str]) -> list[str]:
    """``AU01`` for ``AU01_r`` (feature column names of the ``aus`` kind)."""
    return [c[:-2] if c.endswith("_r") else c for c in columns]


def train_model(dataset: str | Path, features: str, model: str, pca: int | None = None,
                extractor: str | None = None, seed: int = 0, test_fraction: float = 0.2,
                keep_all_aus: bool = False, reg: Any = None) -> tuple[Any, dict[str, Any]]:
    """Fit one model on the training holds of a dataset; return the estimator and the metadata a
    model file stores (:mod:`faceapp.learn.modelfile`).

    The saved model is the one fitted on the training holds only, so the test RMSE in its metadata
    is an honest figure for it.  With ``features="aus"`` the AUs no actuator moves on the training
    holds are left out (as in the paper) unless ``keep_all_aus``.
    """
    from datetime import datetime, timezone

    from faceapp.learn.correlation import unmoved_au_columns

    data = load_training_data(dataset, kinds=(features,), extractor=extractor)[features]
    train_rows, test_rows = split_by_hold(data.holds, test_fraction, seed)
    excluded: list[str] = []
    if features == "aus" and not keep_all_aus:
        excluded = unmoved_au_columns(data.Y[train_rows], data.X[train_rows], data.actuators, data.feature_names)
        data = data.without_features(excluded)
    X, Y = data.X, data.Y
    fitted = fit_model(model, X[train_rows], Y[train_rows], pca=pca, seed=seed, reg=reg)
    rmse = rmse_per_actuator(Y[test_rows], predict(fitted.estimator, X[test_rows]))
    base = rmse_per_actuator(Y[test_rows], np.broadcast_to(Y[train_rows].mean(axis=0), Y[test_rows].shape))
    head = data.head
    meta = {
        "head_name": head.name,
        "head": head.to_dict(),
        "actuators": data.actuators,
        "actuator_labels": [head.actuator(a).label for a in data.actuators],
        "feature_kind": features,
        "feature_names": data.feature_names,
        "feature_params": data.params,
        "n_features": int(X.shape[1]),
        "excluded_features": excluded,
        "extractor": data.extractor,
        "model": model,
        "pca": pca,
        "best_params": {k: (v if isinstance(v, (int, float, str, bool)) or v is None else str(v))
                        for k, v in fitted.best_params.items()},
        "feature_ranges": {"min": X[train_rows].min(axis=0), "max": X[train_rows].max(axis=0)},
        "target_ranges": {"min": Y[train_rows].min(axis=0), "max": Y[train_rows].max(axis=0)},
        "test_rmse": {a: round(float(v), 4) for a, v in zip(data.actuators, rmse)},
        "test_mean_rmse": round(float(rmse.mean()), 4),
        "baseline_rmse": {a: round(float(v), 4) for a, v in zip(data.actuators, base)},
        "n_train": int(len(train_rows)),
        "n_test": int(len(test_rows)),
        "seed": seed,
        "test_fraction": test_fraction,
        "dataset": str(Path(dataset).resolve()),
        "fit_seconds": round(fitted.fit_seconds, 3),
        "created": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "app_version": __version__,
    }
    return fitted.estimator, meta

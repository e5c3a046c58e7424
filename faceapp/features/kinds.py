"""Feature kinds: the vectors a model learns from, built from a feature table or from observations.

A kind is a :class:`FeatureKind`: plugins contribute them through the ``faceapp_feature_kinds`` hook
and training, evaluation and model files look them up by name in the feature-kind registry
(``faceapp.plugins.registries().feature_kinds``), so a plugin's kind is used exactly like a built-in.
The built-ins (registered by :mod:`faceapp.features.builtin`):

================  =====  ==========================================================================
kind              size   what
================  =====  ==========================================================================
``aus``           17     OpenFace's AU intensities (0-5), in :data:`faceapp.data.observation.AU_NAMES`
                         order (Auflem et al. 2022).
``landmarks``     204    the 68 3D landmarks centred on their centroid and rotated to a frontal
                         view by the head pose (Heisler & Becker-Asano 2024): ``R^T (X_i - mean)``
                         with ``R`` from ``pose_Rx..Rz``; flattened in OpenFace column order
                         (``X_0..X_67, Y_0..Y_67, Z_0..Z_67``).  Centring on the centroid rather
                         than on ``pose_T`` makes the vector independent of where the pose
                         estimator puts the head's origin.
``distances``     2278   the Euclidean distances between all pairs of the 68 3D landmarks, in
                         ``scipy.spatial.distance.pdist`` order ((0,1), (0,2), ..., (66,67)); they
                         do not depend on the pose at all.
``appearance``    2304   the face's grey-level appearance aligned by its landmarks; needs the frames
                         and describes this head's own face (:mod:`faceapp.features.appearance`).
================  =====  ==========================================================================

The paper's three kinds are computed from observation arrays alone (:class:`ObservationKind`,
defined here).  Rows of frames without a face (``success = 0``) are NaN, so they can never be
mistaken for a face; :func:`hold_average` averages the frames of one static hold and skips them (the
7-frame averaging of the original study smooths the extractor's frame-to-frame jitter).

``build(kind, source)`` computes one of this module's kinds from a
:class:`~faceapp.data.featurefile.FeatureTable`, a list of
:class:`~faceapp.data.observation.Observation` or one observation.
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any, Callable, Mapping, Sequence, Union

import numpy as np

from faceapp.util.errors import UserError
from faceapp.features.facemodel import euler_to_matrix
from faceapp.data.featurecolumns import AU_COLUMNS, LANDMARKS_3D_COLUMNS
from faceapp.data.featurefile import FeatureTable
from faceapp.data.observation import AU_NAMES, N_LANDMARKS, Observation

if TYPE_CHECKING:
    from faceapp.data.dataset import Dataset

Source = Union[FeatureTable, Sequence[Observation], Observation]

PAIRS_I, PAIRS_J = np.triu_indices(N_LANDMARKS, k=1)
"""Landmark index pairs of the ``distances`` features, in ``pdist`` order."""
N_PAIRS = int(PAIRS_I.shape[0])  # 2278


class FeatureKind:
    """One kind of feature vector: what a ``faceapp_feature_kinds`` hookimpl returns.

    The core knows a kind only through this interface: training asks it for features of a dataset's
    feature table, a model file stores its name and its state, and live use asks it for the features
    of one observation.  Subclass it, set the class attributes and override the methods.

    **State.**  A kind may need something fitted to the dataset (``appearance``: where the crop lies,
    from the neutral holds).  :meth:`fit` computes it before the train/test split (it must not look
    at the commanded values), :meth:`save_state` turns it into JSON values stored in the model file
    (``feature_params``), and :meth:`load_state` turns those back when the model is loaded.  Every
    build method gets the state; stateless kinds keep the defaults (state ``None``).
    """

    # ``name`` and ``description`` have no class-level default, so a dataclass subclass can declare
    # them as ordinary fields (``ObservationKind``).
    name: str
    description: str
    transfers: bool = True
    """Whether a model of this kind can be fed a human face (mirror mode): true for kinds built from
    landmarks or AUs, which a person's face has too; false for ``appearance``, which describes the
    head's own face."""
    needs_image: bool = False
    """Whether features need the camera image, not only the observation (and a dataset's frames)."""

    def fit(self, ds: Dataset, table: FeatureTable) -> Any:
        """State fitted on a dataset (``table`` is its whole feature file, one row per sample)."""
        return None

    def save_state(self, state: Any) -> dict[str, Any] | None:
        """The state as JSON-safe values, for the model file."""
        return None

    def load_state(self, saved: Mapping[str, Any] | None) -> Any:
        """The state back from what :meth:`save_state` wrote (``None`` if nothing was saved)."""
        return None

    def columns(self, state: Any) -> list[str]:
        """Names of the vector's columns (``AU01_r``, ``X_0``, ``d_0_1``, ``px_0``, ...)."""
        raise NotImplementedError

    def from_table(self, table: FeatureTable, state: Any, frames: Sequence[Path] | None = None) -> np.ndarray:
        """``(len(table), d)`` features, NaN rows where there is no face.  ``frames`` is the image
        file of each row when the table belongs to a dataset (``None`` for a feature file alone);
        a kind that needs the pixels refuses to work without them (:class:`UserError`)."""
        raise NotImplementedError

    def from_observation(self, observation: Observation, state: Any, image: np.ndarray | None = None
                         ) -> np.ndarray:
        """``(d,)`` features of one live frame, NaN when it has no face.  ``image`` is the camera
        frame (BGR), given when :attr:`needs_image`."""
        raise NotImplementedError

    def __repr__(self) -> str:
        return f"<{type(self).__name__} {self.name!r}>"


@dataclass(frozen=True, repr=False)
class ObservationKind(FeatureKind):
    """A stateless kind computed from observation arrays alone (the paper's three kinds)."""

    name: str
    description: str
    dim: int
    groups: tuple[str, ...]
    """Observation groups it needs (``aus``, ``landmarks_3d``, ``pose``)."""
    compute: Callable[["_Arrays"], np.ndarray]
    column_names: Callable[[], list[str]]
    transfers: bool = True

    def columns(self, state: Any = None) -> list[str]:
        return self.column_names()

    def from_table(self, table: FeatureTable, state: Any = None, frames: Sequence[Path] | None = None
                   ) -> np.ndarray:
        return build(self, table)

    def from_observation(self, observation: Observation, state: Any = None, image: np.ndarray | None = None
                         ) -> np.ndarray:
        return build(self, observation)[0]


@dataclass
class _Arrays:
    """The observation arrays a kind may need, stacked over rows."""

    success: np.ndarray
    aus: np.ndarray | None = None
    landmarks_3d: np.ndarray | None = None
    pose_r: np.ndarray | None = None


# -- the computations --------------------------------------------------------------------------------

def frontal_landmarks(landmarks_3d: np.ndarray, pose_r: np.ndarray) -> np.ndarray:
    """``(n, 68, 3)`` landmarks centred on their centroid and rotated into head coordinates
    (``R^T (X - mean)``, i.e. as if the face looked straight into the camera)."""
    lm = np.asarray(landmarks_3d, dtype=float).reshape(-1, N_LANDMARKS, 3)
    rot = euler_to_matrix(np.asarray(pose_r, dtype=float).reshape(-1, 3))
    centred = lm - lm.mean(axis=1, keepdims=True)
    # Row vectors: (R^T x)^T = x^T R.
    return np.einsum("nkj,nji->nki", centred, rot)


def _landmarks(a: _Arrays) -> np.ndarray:
    f = frontal_landmarks(a.landmarks_3d, a.pose_r)
    return f.transpose(0, 2, 1).reshape(f.shape[0], 3 * N_LANDMARKS)


def pairwise_distances(landmarks_3d: np.ndarray) -> np.ndarray:
    """``(n, 2278)`` distances between all landmark pairs of ``(n, 68, 3)`` landmarks.

    One ``scipy.spatial.distance.pdist`` per frame (about 0.02 ms each) is faster than one big
    vectorised difference, which has to build an ``(n, 2278, 3)`` temporary.
    """
    from scipy.spatial.distance import pdist   # here: scipy.spatial takes 0.2 s to import, the CLI's start needs none

    lm = np.asarray(landmarks_3d, dtype=float).reshape(-1, N_LANDMARKS, 3)
    out = np.empty((lm.shape[0], N_PAIRS))
    for i in range(lm.shape[0]):
        out[i] = pdist(lm[i])
    return out


def _distances(a: _Arrays) -> np.ndarray:
    return pairwise_distances(a.landmarks_3d)


def _aus(a: _Arrays) -> np.ndarray:
    return np.asarray(a.aus, dtype=float).reshape(-1, len(AU_NAMES)).copy()


FEATURE_KINDS: dict[str, ObservationKind] = {
    "aus": ObservationKind(
        "aus", "17 action-unit intensities (0-5)", len(AU_NAMES), ("aus",), _aus,
        lambda: list(AU_COLUMNS)),
    "landmarks": ObservationKind(
        "landmarks", "68 3D landmarks, centred and rotated to frontal by the head pose (204 values)",
        3 * N_LANDMARKS, ("landmarks_3d", "pose"), _landmarks,
        lambda: list(LANDMARKS_3D_COLUMNS)),
    "distances": ObservationKind(
        "distances", "distances between all 2278 pairs of 3D landmarks", N_PAIRS, ("landmarks_3d",),
        _distances, lambda: [f"d_{i}_{j}" for i, j in zip(PAIRS_I, PAIRS_J)]),
}
"""The paper's kinds, defined here (and registered, with ``appearance``, by
:mod:`faceapp.features.builtin`).  Code that takes any kind looks it up in the registry instead."""


def feature_kind(name: str | ObservationKind) -> ObservationKind:
    """One of this module's kinds (:data:`FEATURE_KINDS`) by name."""
    if isinstance(name, ObservationKind):
        return name
    try:
        return FEATURE_KINDS[name]
    except KeyError:
        raise UserError(f"unknown feature kind {name!r}; known: {', '.join(FEATURE_KINDS)}") from None


def feature_names(kind: str | ObservationKind) -> list[str]:
    """Column names of one of this module's kinds (``AU01_r``, ``X_0``, ``d_0_1``, ...)."""
    return feature_kind(kind).column_names()


# -- gathering arrays from a source --------------------------------------------------------------------

def _gather(kind: ObservationKind, source: Source) -> _Arrays:
    if isinstance(source, FeatureTable):
        why = f"feature kind {kind.name!r} needs them"
        source.require(*kind.groups, why=why)
        return _Arrays(
            success=source.success,
            aus=source.aus if "aus" in kind.groups else None,
            landmarks_3d=source.landmarks_3d if "landmarks_3d" in kind.groups else None,
            pose_r=source.pose_r if "pose" in kind.groups else None)
    obs = [source] if isinstance(source, Observation) else list(source)
    n = len(obs)
    return _Arrays(
        success=np.array([bool(o.success) for o in obs], dtype=bool),
        aus=np.array([np.asarray(o.aus, float) for o in obs]).reshape(n, len(AU_NAMES))
        if "aus" in kind.groups else None,
        landmarks_3d=np.array([np.asarray(o.landmarks_3d, float) for o in obs]).reshape(n, N_LANDMARKS, 3)
        if "landmarks_3d" in kind.groups else None,
        pose_r=np.array([np.asarray(o.pose_r, float) for o in obs]).reshape(n, 3)
        if "pose" in kind.groups else None)


def build(kind: str | ObservationKind, source: Source) -> np.ndarray:
    """``(n, dim)`` feature vectors of one of this module's kinds for every row/observation of
    ``source``.

    Rows without a face are NaN.  A feature table lacking the needed columns raises
    :class:`UserError` naming them.
    """
    k = feature_kind(kind)
    arrays = _gather(k, source)
    n = arrays.success.shape[0]
    out = np.full((n, k.dim), np.nan)
    ok = arrays.success
    if ok.any():
        sub = _Arrays(success=ok[ok],
                      aus=None if arrays.aus is None else arrays.aus[ok],
                      landmarks_3d=None if arrays.landmarks_3d is None else arrays.landmarks_3d[ok],
                      pose_r=None if arrays.pose_r is None else arrays.pose_r[ok])
        out[ok] = k.compute(sub)
    return out


def hold_average(features: np.ndarray, holds: Sequence[Sequence[int] | np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """Mean feature vector of each static hold, ignoring frames without a face.

    ``holds`` lists the row numbers of each hold (e.g. ``[h.rows for h in dataset.holds()]``).
    Returns ``(means (n_holds, dim), counts (n_holds,))``; ``counts`` is the number of frames with
    a face that went into each mean, and a hold with none is a NaN row with count 0.
    """
    x = np.asarray(features, dtype=float)
    if x.ndim != 2:
        raise ValueError(f"features must be (n, dim), got shape {x.shape}")
    means = np.full((len(holds), x.shape[1]), np.nan)
    counts = np.zeros(len(holds), dtype=np.int64)
    for h, rows in enumerate(holds):
        block = x[np.asarray(rows, dtype=np.int64)]
        good = np.isfinite(block).all(axis=1)
        counts[h] = int(good.sum())
        if counts[h]:
            means[h] = block[good].mean(axis=0)
    return means, counts


def holds_from_labels(labels: Sequence[int] | np.ndarray) -> tuple[np.ndarray, list[np.ndarray]]:
    """Group rows by a per-row hold label (e.g. ``samples.step``), keeping first-seen order:
    returns ``(unique labels, row numbers of each)`` for :func:`hold_average`."""
    lab = np.asarray(labels)
    uniq, first = np.unique(lab, return_index=True)
    order = uniq[np.argsort(first)]
    return order, [np.flatnonzero(lab == u) for u in order]

"""Trained model files: one file holding a fitted pipeline and everything needed to use it safely.

A model file is a ZIP archive with two members:

``faceapp-model.json``  the manifest: ``format`` (``"faceapp-model"``), ``format_version``, the
                        SHA-256 of the pipeline bytes, and the metadata (head description, actuator
                        order, feature kind, extractor, training feature ranges, test RMSE, app
                        version, ...).
``pipeline.skops``      the fitted scikit-learn estimator, written with :mod:`skops.io`.

Why not pickle: unpickling runs whatever code the file names.  ``skops.io`` rebuilds objects from a
schema and refuses types it does not trust; we pass it only the types of :func:`allowed_types` (an
explicit allow-list on top of skops' own list of safe scikit-learn and numpy types), never
``trusted=True``.  A file that names any other type is refused before anything is built.  The
allow-list is :data:`BASE_TYPES` plus the ``skops_types`` every registered regressor kind declares
(:class:`faceapp.learn.regressor.RegressorKind`), so a plugin's regressor loads without an edit of the
core, and a type no installed plugin vouches for is still refused.

The feature kind is stored by name with its fitted state (``feature_params``, written by the kind's
``save_state``); :meth:`Model.features` finds the kind in the feature-kind registry and rebuilds the
model's input from a live observation, whichever plugin the kind comes from.

The checksum catches a pipeline that was edited or corrupted after saving (a flipped coefficient is
not a security hole, but a model that silently predicts something else is); it is not a signature:
someone able to rewrite the file can rewrite the manifest too, and safety against code execution
comes from the type allow-list, not from the checksum.
"""
from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import TYPE_CHECKING, Any, Mapping

import numpy as np

from faceapp import __version__
from faceapp.util.errors import OutputExistsError, UserError
from faceapp.util.files import atomic_write, check_out_file

if TYPE_CHECKING:
    from faceapp.features.kinds import FeatureKind
    from faceapp.plugins import Registries

FORMAT = "faceapp-model"
FORMAT_VERSION = 1
MANIFEST = "faceapp-model.json"
PIPELINE = "pipeline.skops"

BASE_TYPES: tuple[str, ...] = ()
"""Types the core itself trusts on top of skops' defaults (which cover scikit-learn's estimators,
scalers, PCA and pipelines, and numpy arrays): none so far.  A regressor that needs more (an MLP's
optimiser state, a Gaussian process's kernels) declares them in its ``RegressorKind.skops_types``."""


def allowed_types(reg: Registries | None = None) -> frozenset[str]:
    """The allow-list: :data:`BASE_TYPES` and the ``skops_types`` of every registered regressor kind."""
    if reg is None:
        from faceapp.plugins import registries

        reg = registries()
    types = set(BASE_TYPES)
    for kind in reg.regressors:
        types.update(getattr(kind, "skops_types", ()))
    return frozenset(types)


@dataclass
class Model:
    """A loaded (or just trained) model: the fitted estimator and its metadata.

    ``reg`` is where its feature kind is looked up (by default the process-wide registries)."""

    estimator: Any
    meta: dict[str, Any] = field(default_factory=dict)
    reg: Registries | None = field(default=None, repr=False, compare=False)

    @property
    def actuators(self) -> list[str]:
        """Names of the predicted actuators, in output column order."""
        return list(self.meta.get("actuators", []))

    @property
    def feature_kind(self) -> str:
        return str(self.meta.get("feature_kind", ""))

    @property
    def transfers(self) -> bool:
        """Whether the model can be fed a human face (its feature kind's ``transfers``)."""
        return bool(self._kind.transfers)

    def features(self, observation: Any, image: np.ndarray | None = None) -> np.ndarray:
        """The model's input vector for one frame: its feature kind built from ``observation`` (a
        :class:`~faceapp.data.observation.Observation`) with the state saved at training time,
        restricted to the columns it was trained on (AUs left out in training stay out).  Kinds
        that need pixels (``appearance``) also need the frame ``image``.  NaN when the frame has no
        face."""
        kind = self._kind
        if kind.needs_image and image is None:
            raise UserError(f"a {kind.name} model needs the camera frame as well as the landmarks")
        x = np.asarray(kind.from_observation(observation, self._feature_state, image), dtype=float)
        return x[self._columns]

    # What the per-frame calls need from the metadata, worked out on first use, not on every frame.
    @cached_property
    def _kind(self) -> FeatureKind:
        if self.reg is None:
            from faceapp.plugins import registries

            reg = registries()
        else:
            reg = self.reg
        try:
            return reg.feature_kinds.get(self.feature_kind)
        except UserError as exc:
            raise UserError(f"this model was trained on feature kind {self.feature_kind!r}, which no "
                            f"installed plugin provides ({exc})") from None

    @cached_property
    def _feature_state(self) -> Any:
        return self._kind.load_state(self.meta.get("feature_params"))

    @cached_property
    def _columns(self) -> list[int]:
        """Positions of the trained feature columns in the full vector of the model's kind."""
        names = self._kind.columns(self._feature_state)
        index = {n: i for i, n in enumerate(names)}
        wanted = self.meta.get("feature_names") or names
        missing = [n for n in wanted if n not in index]
        if missing:
            raise UserError(f"this model's feature columns ({', '.join(missing[:3])}, ...) are not columns "
                            f"of feature kind {self.feature_kind!r} as installed; was the kind changed?")
        return [index[n] for n in wanted]

    @cached_property
    def _head(self) -> Any:
        from faceapp.hardware.head import head_from_dict

        return head_from_dict(self.meta["head"], source="model file")

    def actuator_values(self, observation: Any, image: np.ndarray | None = None) -> dict[str, float] | None:
        """Predicted values for one frame, clamped to each actuator's limits in the stored head
        description; None when the frame has no face."""
        x = self.features(observation, image)
        if not np.isfinite(x).all():
            return None
        y = self.predict(x)
        return {a: self._head.actuator(a).clamp(float(v)) for a, v in zip(self.actuators, y)}

    def predict(self, features: np.ndarray) -> np.ndarray:
        """Actuator values for one feature vector ``(d,)`` or many ``(n, d)``."""
        x = np.asarray(features, dtype=float)
        one = x.ndim == 1
        x2 = x.reshape(1, -1) if one else x
        want = self.meta.get("n_features")
        if want is not None and x2.shape[1] != int(want):
            raise UserError(f"model expects {want} {self.feature_kind} features, got {x2.shape[1]}")
        y = np.asarray(self.estimator.predict(x2), dtype=float).reshape(x2.shape[0], -1)
        return y[0] if one else y


def save_model(path: str | Path, estimator: Any, meta: Mapping[str, Any], overwrite: bool = False) -> Path:
    """Write ``estimator`` and ``meta`` to ``path`` (written to a temporary file, then renamed).

    Refuses to replace an existing file unless ``overwrite``.
    """
    import skops.io as sio

    path = Path(path)
    if path.exists() and not overwrite:
        raise OutputExistsError(f"model file {path} already exists; choose another name, or allow replacing it")
    if path.is_dir():
        raise UserError(f"{path} is a folder; give a file name for the model")
    blob = sio.dumps(estimator)
    manifest = {
        "format": FORMAT,
        "format_version": FORMAT_VERSION,
        "app_version": __version__,
        "pipeline_sha256": hashlib.sha256(blob).hexdigest(),
        "meta": _plain(dict(meta)),
    }
    manifest["meta"].setdefault("app_version", __version__)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with atomic_write(path, binary=True) as fh, \
                zipfile.ZipFile(fh, "w", compression=zipfile.ZIP_DEFLATED) as zf:
            zf.writestr(MANIFEST, json.dumps(manifest, indent=2, allow_nan=True))
            zf.writestr(PIPELINE, blob)
    except OSError as exc:
        raise UserError(f"cannot write model file {path}: {exc}") from None
    return path


def check_model_out(path: str | Path, overwrite: bool = False) -> Path:
    """Refuse an unusable model path before any work: existing file (unless ``overwrite``), a folder,
    a missing or unwritable parent folder.  ``save_model`` may then still fail on a full disk."""
    return check_out_file(path, overwrite, example="model.faceapp")


def load_model(path: str | Path, reg: Registries | None = None) -> Model:
    """Read a model file; a missing, foreign, tampered or unsafe file raises :class:`UserError`.

    ``reg`` (by default the process-wide registries) supplies the allow-list's regressor types and,
    later, the model's feature kind."""
    import skops.io as sio

    path = Path(path)
    if not path.is_file():
        raise UserError(f"model file {path} does not exist" if not path.exists()
                        else f"{path} is not a model file (it is a folder)")
    try:
        with zipfile.ZipFile(path) as zf:
            names = set(zf.namelist())
            if MANIFEST not in names or PIPELINE not in names:
                raise UserError(f"{path} is not a faceapp model file (no {MANIFEST}); "
                                "train one with `faceapp train`")
            raw_manifest = zf.read(MANIFEST)
            blob = zf.read(PIPELINE)
    except zipfile.BadZipFile:
        raise UserError(f"{path} is not a faceapp model file (not a ZIP archive, or damaged)") from None
    except (zipfile.LargeZipFile, OSError, RuntimeError, EOFError) as exc:
        raise UserError(f"cannot read model file {path}: {exc}") from None
    except Exception as exc:  # noqa: BLE001 - a damaged member (bad CRC, bad compression) lands here
        raise UserError(f"{path} is damaged: {type(exc).__name__}: {exc}") from None
    try:
        manifest = json.loads(raw_manifest.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UserError(f"{path}: the manifest {MANIFEST} is not valid JSON ({exc})") from None
    if not isinstance(manifest, dict) or manifest.get("format") != FORMAT:
        raise UserError(f"{path} is not a faceapp model file (manifest format is "
                        f"{manifest.get('format') if isinstance(manifest, dict) else manifest!r})")
    version = manifest.get("format_version")
    if version != FORMAT_VERSION:
        raise UserError(f"{path}: model format version {version!r} is not supported "
                        f"(this faceapp {__version__} reads version {FORMAT_VERSION})")
    if hashlib.sha256(blob).hexdigest() != manifest.get("pipeline_sha256"):
        raise UserError(f"{path}: the pipeline does not match its checksum: the file was modified or "
                        "damaged after it was saved; refusing to load it")
    try:
        untrusted = sio.get_untrusted_types(data=blob)
    except Exception as exc:  # noqa: BLE001 - skops raises various errors on malformed input
        raise UserError(f"{path}: the pipeline is not a valid skops file ({type(exc).__name__}: {exc})") \
            from None
    allowed = allowed_types(reg)
    unknown = sorted(t for t in untrusted if t not in allowed)
    if unknown:
        raise UserError(f"{path}: refusing to load: the pipeline names type(s) not on faceapp's allow-list: "
                        f"{', '.join(unknown)} (a regressor plugin declares the types its models need in "
                        f"RegressorKind.skops_types; is the plugin that trained this model installed?)")
    try:
        estimator = sio.loads(blob, trusted=list(untrusted))
    except Exception as exc:  # noqa: BLE001
        raise UserError(f"{path}: the pipeline could not be rebuilt ({type(exc).__name__}: {exc})") \
            from None
    if not callable(getattr(estimator, "predict", None)):
        raise UserError(f"{path}: the stored object ({type(estimator).__name__}) is not a regressor")
    meta = manifest.get("meta")
    if not isinstance(meta, dict):
        raise UserError(f"{path}: the manifest has no metadata")
    return Model(estimator, meta, reg=reg)


def read_manifest(path: str | Path) -> dict[str, Any]:
    """The manifest only (no pipeline is built): for listing models cheaply."""
    try:
        with zipfile.ZipFile(path) as zf:
            return json.loads(zf.read(MANIFEST).decode("utf-8"))
    except (OSError, KeyError, zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise UserError(f"{path} is not a faceapp model file ({exc})") from None


def _plain(obj: Any) -> Any:
    """Metadata as JSON-safe values (numpy arrays and scalars become lists and numbers)."""
    if isinstance(obj, Mapping):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return _plain(obj.tolist())
    if isinstance(obj, np.generic):
        return obj.item()
    return obj

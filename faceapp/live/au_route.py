"""The AU route of mirror mode: a person's action units drive the head, no landmarks, no calibration.

The geometric route (:mod:`faceapp.live.alignment` + the model's landmark features) needs the
person's landmarks and their neutral face.  The AU route needs neither:

1. **AU intensities** on OpenFace's 0-5 scale: from ARKit blendshapes through the table
   ``au_map.toml`` (:class:`AuMap`; a weighted sum of shapes per AU, the sources of the mapping are
   cited in the table), or a source's own AUs as they are (an OpenFace CSV's ``AUxx_r``, FACSvatar's
   ``au_r``, the extractor's estimates for camera frames).
2. **Per-AU range alignment** (:class:`AuRange`): each AU is mapped linearly from the person's range
   onto the robot's (the training holds' range, stored in the model file by ``faceapp train``).  The
   person's range is read from the session itself over a sliding window: its low end is a low
   percentile (OpenFace's AUs have a person-specific offset at rest; ARKit's rest is 0), its high end
   a high percentile but never less than :data:`PRIOR_SPAN` above the low end, so a person who has
   not yet smiled does not have their first twitch read as a full smile.
3. **AUs -> actuators**: the model file's AU regressor (fitted by ``faceapp train`` on the dataset's
   AU features, :func:`faceapp.learn.training.fit_au_route`), clipped to the actuator limits by the loop.

:func:`make_route` chooses the route (``--route geometric|au|auto``) from what the source gives:

- ``auto``: a source that gives blendshapes -> ``au`` (it has no landmarks); a source that gives
  landmarks (camera frames through an extractor, an OpenFace CSV with the model's columns) ->
  ``geometric`` (on the simulated people it is the better route, docs/MIRROR.md); a file with AUs
  but without the columns the model needs -> ``au``.  A model file from before the AU route then
  mirrors landmark sources only, and a blendshape source with it is refused with a request to retrain.
- ``au`` with a source that gives neither AUs nor blendshapes, or ``geometric`` with a blendshape
  source, is refused before the first frame.

A blendshape source's values come filtered by its tracker (ARKit smooths them on the phone), so
:attr:`AuRoute.prefiltered` is true for it and the loop's default smoothing (``auto``,
:mod:`faceapp.live.smoothing`) adds none; a source may say otherwise with a ``prefiltered``
attribute.  AUs (OpenFace's, FACSvatar's ``au_r``, the extractor's) are estimated frame by frame
and keep the one-euro filter.

For the summary's ``descriptor_r`` a blendshape source's face is described by weighted sums of its
shapes (the ``[descriptors]`` tables of ``au_map.toml``: JawOpen, smile/stretch, brow, blink) and
correlated with the robot's landmark descriptors (:mod:`faceapp.features.descriptors`).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from faceapp.data.observation import AU_NAMES, BLENDSHAPE_NAMES, Observation
from faceapp.features.descriptors import DESCRIPTORS
from faceapp.util.errors import FileProblemsError, UserError
from faceapp.util.untrusted import parse_toml, read_regular_text

ROUTES: tuple[str, ...] = ("auto", "geometric", "au")
MAP_FILE = "au_map.toml"
MAX_MAP_BYTES = 1 << 20

WINDOW = 1800
"""Frames of the person's AUs the range is read from (a minute at 30 fps): long enough to hold a
whole range of expressions, short enough to follow a new person."""
LOW_PERCENTILE = 5.0
HIGH_PERCENTILE = 99.0
PRIOR_SPAN = 1.5
"""The person's range of an AU is at least this wide (0-5 scale) above its low end; before the
window holds :data:`MIN_HISTORY` frames it is [0, PRIOR_SPAN]."""
MIN_HISTORY = 30
UPDATE_EVERY = 10
"""The range is recomputed every this many frames (percentiles of the window: ~0.3 ms)."""


# -- the table ----------------------------------------------------------------------------------------
@dataclass(frozen=True)
class AuMap:
    """``au_map.toml`` parsed: ``weights`` (17 AUs x 52 shapes), ``scale``, and the descriptor sums
    (4 descriptors x 52 shapes, plus offsets)."""

    weights: np.ndarray
    scale: float
    descriptor_weights: np.ndarray
    descriptor_offsets: np.ndarray
    source: str = "built-in au_map.toml"

    def aus(self, blendshapes: np.ndarray) -> np.ndarray:
        """The 17 AU intensities (:data:`AU_NAMES` order, 0..scale) of 52 blendshapes."""
        b = np.asarray(blendshapes, dtype=float)
        return np.clip(self.scale * (self.weights @ b), 0.0, self.scale)

    def descriptors(self, blendshapes: np.ndarray) -> np.ndarray:
        """The four descriptor sums (:data:`DESCRIPTORS` order) of 52 blendshapes."""
        return self.descriptor_weights @ np.asarray(blendshapes, dtype=float) + self.descriptor_offsets


def _weights(table: Any, where: str, problems: list[tuple[str, str]], offset_ok: bool = False
             ) -> tuple[np.ndarray, float]:
    row = np.zeros(len(BLENDSHAPE_NAMES))
    offset = 0.0
    if not isinstance(table, dict) or not table:
        problems.append((where, "must be a table of blendshape = weight"))
        return row, offset
    for name, w in table.items():
        if isinstance(w, bool) or not isinstance(w, (int, float)) or not np.isfinite(w):
            problems.append((f"{where}.{name}", f"must be a finite number, got {w!r}"))
        elif offset_ok and name == "offset":
            offset = float(w)
        elif name not in BLENDSHAPE_NAMES:
            close = [n for n in BLENDSHAPE_NAMES if n.lower() == str(name).lower()]
            hint = f" (did you mean {close[0]}?)" if close else " (ARKit names, as Live Link Face spells them)"
            problems.append((f"{where}.{name}", f"is not an ARKit blendshape{hint}"))
        else:
            row[BLENDSHAPE_NAMES.index(name)] = float(w)
    return row, offset


def parse_au_map(data: Mapping[str, Any], source: str) -> AuMap:
    """Check a parsed table; every problem by field path at once (:class:`FileProblemsError`)."""
    problems: list[tuple[str, str]] = []
    unknown = [k for k in data if k not in ("scale", "au", "descriptors")]
    problems += [(k, "unknown key (expected scale, au, descriptors)") for k in unknown]
    scale = data.get("scale", 5.0)
    if isinstance(scale, bool) or not isinstance(scale, (int, float)) or not 0 < scale <= 100:
        problems.append(("scale", f"must be a number in (0, 100], got {scale!r}"))
        scale = 5.0
    aus = data.get("au")
    W = np.zeros((len(AU_NAMES), len(BLENDSHAPE_NAMES)))
    if not isinstance(aus, dict) or not aus:
        problems.append(("au", "must be a table of [au.AUxx] tables"))
    else:
        for au, table in aus.items():
            if au not in AU_NAMES:
                problems.append((f"au.{au}", f"is not one of OpenFace's AUs ({', '.join(AU_NAMES)})"))
                continue
            W[AU_NAMES.index(au)], _ = _weights(table, f"au.{au}", problems)
    desc = data.get("descriptors", {})
    D = np.zeros((len(DESCRIPTORS), len(BLENDSHAPE_NAMES)))
    off = np.zeros(len(DESCRIPTORS))
    if not isinstance(desc, dict):
        problems.append(("descriptors", "must be a table of [descriptors.NAME] tables"))
    else:
        for name, table in desc.items():
            if name not in DESCRIPTORS:
                problems.append((f"descriptors.{name}", f"is not a descriptor ({', '.join(DESCRIPTORS)})"))
                continue
            j = DESCRIPTORS.index(name)
            D[j], off[j] = _weights(table, f"descriptors.{name}", problems, offset_ok=True)
    if problems:
        raise FileProblemsError(source, problems)
    return AuMap(W, float(scale), D, off, source)


def load_au_map(path: str | Path | None = None) -> AuMap:
    """The built-in table, or ``path`` (same form) instead."""
    if path is None:
        text, source = resources.files("faceapp.live").joinpath(MAP_FILE).read_text(encoding="utf-8"), \
            f"built-in {MAP_FILE}"
    else:
        text, source = read_regular_text(path, MAX_MAP_BYTES, "AU map", encoding="utf-8-sig"), str(path)
    try:
        data = parse_toml(text)
    except UserError as exc:
        raise FileProblemsError(source, [("", str(exc))]) from None
    return parse_au_map(data, source)


# -- range alignment ----------------------------------------------------------------------------------
class AuRange:
    """Per-AU linear map of a person's AU range onto the robot's (see the module docstring)."""

    def __init__(self, robot_low: np.ndarray, robot_high: np.ndarray, window: int = WINDOW):
        self.robot_low = np.asarray(robot_low, dtype=float)
        self.robot_high = np.asarray(robot_high, dtype=float)
        self.window = int(window)
        self.reset()

    def reset(self) -> None:
        """Forget the person (another one took over)."""
        self._history: deque[np.ndarray] = deque(maxlen=self.window)
        self.low = np.zeros_like(self.robot_low)
        self.high = self.low + PRIOR_SPAN
        self._since = 0

    def _update(self) -> None:
        if len(self._history) < MIN_HISTORY:
            return
        h = np.array(self._history)
        low, high = np.percentile(h, (LOW_PERCENTILE, HIGH_PERCENTILE), axis=0)
        self.low = low
        self.high = np.maximum(high, low + PRIOR_SPAN)

    def __call__(self, aus: np.ndarray) -> np.ndarray:
        """The robot's equivalent of one frame's AUs (after adding them to the person's window)."""
        a = np.asarray(aus, dtype=float)
        self._history.append(a)
        self._since += 1
        if self._since >= UPDATE_EVERY or len(self._history) == MIN_HISTORY:
            self._since = 0
            self._update()
        level = np.clip((a - self.low) / (self.high - self.low), 0.0, 1.0)
        return self.robot_low + level * (self.robot_high - self.robot_low)

    def state(self, names: list[str]) -> dict[str, Any]:
        return {"frames_seen": len(self._history),
                "human": {n: [round(float(lo), 3), round(float(hi), 3)] for n, lo, hi in zip(names, self.low,
                                                                                               self.high)},
                "robot": {n: [round(float(lo), 3), round(float(hi), 3)] for n, lo, hi in zip(names, self.robot_low,
                                                                                               self.robot_high)}}


# -- the route -----------------------------------------------------------------------------------------
class AuRoute:
    """One session's AU route: observation -> robot-equivalent AUs -> actuator values.

    ``signal`` is ``"blendshapes"`` (mapped through ``au_map``) or ``"aus"`` (taken as they are).
    ``prefiltered``: the source's values are filtered already (default: true for blendshapes, see
    the module docstring)."""

    name = "au"

    def __init__(self, model: Any, signal: str, au_map: AuMap | None = None, prefiltered: bool | None = None):
        route = model.au_route
        if route is None:
            raise UserError("this model file has no AU route (it was trained before faceapp had one); "
                            "retrain it with `faceapp train DATASET --out MODEL` to mirror from AUs or blendshapes")
        if signal not in ("blendshapes", "aus"):
            raise ValueError(f"unknown AU route signal {signal!r}")
        self.model = model
        self.signal = signal
        self.prefiltered = (signal == "blendshapes") if prefiltered is None else bool(prefiltered)
        self.au_map = au_map or load_au_map()
        self.aus = list(route["aus"])
        self._cols = [AU_NAMES.index(a) for a in self.aus]
        self.range = AuRange(np.asarray(route["robot_low"], float), np.asarray(route["robot_high"], float))

    @property
    def needs(self) -> tuple[str, ...]:
        return ("blendshapes",) if self.signal == "blendshapes" else ("aus",)

    def reset(self) -> None:
        self.range.reset()

    def person_aus(self, obs: Observation) -> np.ndarray:
        """The person's 17 AU intensities of one frame (NaN without them).  The route's signal
        first, the other one when a frame lacks it: a FACSvatar stream says only with its first
        message whether it sends ``au_r`` or blendshapes."""
        b = np.asarray(obs.blendshapes, dtype=float)
        a = np.asarray(obs.aus, dtype=float)
        if self.signal == "blendshapes" and np.isfinite(b).all():
            return self.au_map.aus(b)
        if np.isfinite(a).all():
            return a
        if np.isfinite(b).all():
            return self.au_map.aus(b)
        return np.full(len(AU_NAMES), np.nan)

    def usable(self, obs: Observation) -> bool:
        return bool(obs.success) and bool(np.isfinite(self.person_aus(obs)[self._cols]).all())

    def features(self, obs: Observation) -> np.ndarray:
        """The robot-equivalent intensities of the route's AUs (the regressor's input)."""
        return self.range(self.person_aus(obs)[self._cols])

    def predict(self, x: np.ndarray) -> np.ndarray:
        return self.model.predict_from_aus(x)

    def human_descriptors(self, obs: Observation) -> np.ndarray:
        """What the summary correlates with the robot's descriptors: the blendshape sums for a
        blendshape source (NaN without a face)."""
        b = np.asarray(obs.blendshapes, dtype=float)
        if not (obs.success and np.isfinite(b).all()):
            return np.full(len(DESCRIPTORS), np.nan)
        return self.au_map.descriptors(b)

    def state(self) -> dict[str, Any]:
        route = self.model.au_route or {}
        return {"signal": self.signal, "prefiltered": self.prefiltered, "aus": self.aus, "table": self.au_map.source,
                "regressor": route.get("regressor"), "regressor_test_mean_rmse": route.get("test_mean_rmse"),
                "ranges": self.range.state(self.aus)}


def signal_source(source: Any, extractor: Any = None) -> Any:
    """Whose ``groups`` say what a session's faces carry: the source's when it has them (a file, a
    sender), else the extractor's when it declares them (``landmarker``: blendshapes from pixels),
    else the source's (camera frames: the extractor gives landmarks and AUs)."""
    if getattr(source, "groups", None) is None and getattr(extractor, "groups", None) is not None:
        return extractor
    return source


def source_signals(source: Any) -> set[str]:
    """What a source gives: ``blendshapes``, ``aus``, ``landmarks`` (3D landmarks and pose).  A source
    without ``groups`` gives camera frames, which the extractor turns into landmarks and AUs (an
    extractor that declares ``groups`` is asked instead: :func:`signal_source`)."""
    groups = getattr(source, "groups", None)
    if groups is None:
        return {"landmarks", "aus"}
    groups = set(groups)
    out = {g for g in ("blendshapes", "aus") if g in groups}
    if {"landmarks_3d", "pose"} <= groups:
        out.add("landmarks")
    return out


def choose_route(requested: str, model: Any, source: Any, model_groups: tuple[str, ...] = ()) -> tuple[str, str]:
    """``(route, signal)``: ``route`` is ``geometric`` or ``au``; ``signal`` what the AU route reads
    (``blendshapes`` or ``aus``, empty for geometric).  See the module docstring for ``auto``.
    ``model_groups`` are the observation groups the model's own features need."""
    if requested not in ROUTES:
        raise UserError(f"unknown route {requested!r}; use one of {', '.join(ROUTES)}")
    have = source_signals(source)
    groups = getattr(source, "groups", None)
    name = getattr(source, "path", None) or (source.describe() if hasattr(source, "describe") else "the source")
    landmarks_ok = "landmarks" in have and (groups is None or all(g in groups for g in model_groups))
    signal = "blendshapes" if "blendshapes" in have else ("aus" if "aus" in have else "")
    if requested == "geometric":
        if "blendshapes" in have and "landmarks" not in have:
            raise UserError(f"{name} gives ARKit blendshapes, not landmarks: the geometric route cannot use it; "
                            "use --route au (or auto)")
        return "geometric", ""
    if requested == "au":
        if not signal:
            raise UserError(f"{name} gives neither AU intensities nor blendshapes, which --route au needs; "
                            "use --route geometric (or auto)")
        if model.au_route is None:
            AuRoute(model, signal)          # raises the "retrain" message
        return "au", signal
    # auto
    if "blendshapes" in have or not landmarks_ok:
        if not signal or (model.au_route is None and "blendshapes" not in have):
            return "geometric", ""          # the loop's column check names what is missing
        if model.au_route is None:
            AuRoute(model, signal)          # blendshapes need the AU route: the "retrain" message
        return "au", signal
    return "geometric", ""


def make_route(requested: str, model: Any, source: Any, model_groups: tuple[str, ...] = ()) -> AuRoute | None:
    """The session's :class:`AuRoute`, or None for the geometric route."""
    route, signal = choose_route(requested, model, source, model_groups)
    if route != "au":
        return None
    return AuRoute(model, signal, prefiltered=getattr(source, "prefiltered", None))

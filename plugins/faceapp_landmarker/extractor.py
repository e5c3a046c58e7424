"""The ``landmarker`` extractor: the 52 ARKit blendshapes from camera pixels, as an iPhone sends them.

Per frame: the face's crop (from the last frame's mesh while the track holds, else a whole-frame
search by the BlazeFace finder that ``dlib68`` uses: the largest face, the short-range model and
then the full-range one), the 478-point mesh on it (:mod:`faceapp_landmarker.mesh`), and the
blendshape network on the mesh (:mod:`faceapp_landmarker.blendshapes`).  The observation carries
the blendshapes, the face-presence probability as its confidence and the mesh's box; it has no 68
landmarks and no AU estimates (NaN): mirror mode reads it through the AU route, as it reads Live
Link Face (``groups``).

Losing the face: a tracked crop whose presence falls below :data:`~faceapp_landmarker.mesh.MIN_PRESENCE`
is searched for once in the whole frame; if that finds no face (or a crop without one) the frame has
no face and the track is dropped.  The blendshapes are not smoothed (MediaPipe's are frame by frame,
unlike ARKit's on the phone), so ``prefiltered`` is false and the mirror's one-euro filter applies.
"""
from __future__ import annotations

from typing import Any

from faceapp.data.observation import Observation
from faceapp.features.extractor import Extractor
from faceapp.hardware.camera import Frame
from faceapp_cameras.blendshapes import blendshape_observation
from faceapp_dlib.tracker import FaceFinder

from . import blendshapes, mesh
from .mesh import MIN_PRESENCE, FaceMesh, Mesh, Roi, roi_from_detection, roi_from_mesh

MIN_SIDE = 24.0
"""Smallest crop side, pixels, the mesh is run on (a face smaller than about 16 px has no mesh to read)."""


def available() -> str | None:
    from faceapp_dlib.blazeface import missing as detector_missing

    return mesh.missing() or blendshapes.missing() or detector_missing("short")


class LandmarkerExtractor(Extractor):
    """See the module docstring.  Options: ``min_presence`` (0..1), ``detector`` (``short`` or
    ``full``: the whole-frame search's first BlazeFace model), ``min_score`` (its threshold)."""

    name = "landmarker"
    groups = ("blendshapes",)
    """What its observations carry (the mirror's route reads this, as it reads a source's columns)."""
    prefiltered = False

    def __init__(self, *, min_presence: float = MIN_PRESENCE, detector: str = "short",
                 min_score: float | None = None):
        self.finder = FaceFinder(detector, min_score)
        self.mesh = FaceMesh()
        self.shapes = blendshapes.BlendshapeNet()
        self.min_presence = float(min_presence)
        self._roi: Roi | None = None
        self.searches = 0
        """Whole-frame searches so far (the rest of the frames were tracked from the last mesh)."""

    @property
    def stats(self) -> dict[str, int]:
        """How the faces were found, as ``dlib68``'s ``stats`` tells it (benchmarks print it)."""
        return {"whole-frame searches": self.searches}

    def _search(self, image: Any) -> Roi | None:
        self.searches += 1
        found = self.finder.search(image)
        if found is None:
            return None
        return roi_from_detection(found.face_box, found.keypoints[0], found.keypoints[1])

    def _mesh(self, image: Any, roi: Roi | None) -> Mesh | None:
        if roi is None or roi.side < MIN_SIDE:
            return None
        m = self.mesh.run(image, roi)
        return m if m.presence >= self.min_presence else None

    def extract(self, frame: Frame) -> Observation:
        idx, ts = int(frame.index), float(frame.t)
        image = frame.image
        if image is None or image.ndim < 2 or min(image.shape[:2]) < 8:
            self._roi = None
            return Observation.failed(frame=idx, timestamp=ts)
        found = self._mesh(image, self._roi)
        if found is None:
            found = self._mesh(image, self._search(image))
        if found is None:
            self._roi = None
            return Observation.failed(frame=idx, timestamp=ts)
        self._roi = roi_from_mesh(found.points)
        obs = blendshape_observation(self.shapes.run(found.points), frame=idx, timestamp=ts)
        obs.confidence = found.presence
        obs.face_box = found.box()
        return obs

    def reset(self) -> None:
        self._roi = None

    def describe(self) -> str:
        return "the landmarker extractor (MediaPipe face mesh + blendshapes)"

"""Every number of the simulated head in one place: physics, couplings, deformation, camera.

The simulator turns commanded actuator values into a picture in four steps, and each step has its
table here:

1. **Physics** (:class:`ActuatorPhysics`, one per actuator): the commanded value goes through a
   backlash band (hysteresis), then a first-order lag (time constant ``tau``), plus a repeatability
   error drawn at every command change and a slow deterministic jitter.  The resulting *position*
   (still in 0-255 units) is mapped to a *response* by a soft saturating curve: in [0, 1] for
   actuators whose neutral is their minimum, in [-1, 1] around neutral for the centred ones
   (eyeballs, neck).
2. **Drive** (:data:`DRIVE`): responses are mixed linearly into *channels*, the simulator's muscles.
   Off-diagonal entries are the couplings the paper reports for the real head: mouth corner up also
   raises the cheeks, narrows the eyes and wrinkles the nose; the upper eyelid actuator also pulls
   the brows (AU1/2) and touches the lips (AU23/25).
3. **Deformation** (:class:`DeformParams` and :data:`FIELDS`): each smooth channel is a displacement
   of named landmarks (pixels of the 640x480 frame at channel value 1), interpolated into a dense
   field.  The eyelids, gaze, lips and jaw are cut-based operations near the eyes and mouth (the
   lower face drops as a block below the inner-lip line, leaving a dark gap), and the neck is a
   rotation of a depth-mapped head.
4. **Camera** (:class:`CameraParams`): frame rate, sensor noise, lighting flicker.

The ground truth's AU intensities come from the channels through :data:`AU_MAP`.

Landmark indices are 0-based iBUG-68 (dlib/OpenFace): jaw 0-16 (chin 6-10), brows 17-21 (subject's
right = image left) and 22-26, nose bridge 27-30, nostrils 31-35, eyes 36-41 and 42-47 (upper lid
37, 38 / 43, 44; lower lid 40, 41 / 46, 47), outer lips 48-59 (corners 48, 54; upper 49-53; lower
55-59), inner lips 60-67 (upper 61-63, lower 65-67).
"""
from __future__ import annotations

from dataclasses import dataclass

# -- 1. physics ---------------------------------------------------------------------------------------


@dataclass(frozen=True)
class ActuatorPhysics:
    """How one pneumatic actuator follows its command.

    ``tau``: first-order time constant in seconds (a step is 39 % done after 0.05 s and 92 % after
    0.25 s when ``tau`` = 0.1).  ``backlash``: width of the hysteresis band in command units: the
    position target moves only when the command leaves the band, so approaching a value from below
    ends ``backlash/2`` short of it, from above ``backlash/2`` past it (the band narrows to nothing
    at the end stops, so min and max are reached exactly).  ``repeat_sd``: standard
    deviation (units) of the error drawn at each command change.  ``jitter``: amplitude (units) of the
    slow deterministic wobble (a sum of three sines with seeded phases, so it does not depend on how
    often frames are rendered).  ``softness``: steepness of the S-shaped response; larger values
    flatten the response more near both ends.
    """

    tau: float = 0.09
    backlash: float = 4.0
    repeat_sd: float = 1.2
    jitter: float = 0.6
    softness: float = 2.2


DEFAULT_PHYSICS = ActuatorPhysics()

PHYSICS: dict[str, ActuatorPhysics] = {
    "upper_eyelid_down": ActuatorPhysics(tau=0.07, backlash=3.0),
    "eyeball_left_right": ActuatorPhysics(tau=0.06, backlash=2.0, softness=1.6),
    "eyeball_up_down": ActuatorPhysics(tau=0.06, backlash=2.0, softness=1.6),
    "lower_eyelid_up": ActuatorPhysics(tau=0.08),
    "eyebrow_up": ActuatorPhysics(tau=0.09),
    "eyebrow_shrink": ActuatorPhysics(tau=0.09),
    "mouth_corner_up": ActuatorPhysics(tau=0.10, backlash=6.0, repeat_sd=2.0),
    "mouth_corner_back": ActuatorPhysics(tau=0.10, backlash=6.0, repeat_sd=2.0),
    "lip_shrink": ActuatorPhysics(tau=0.10, backlash=5.0, repeat_sd=1.5),
    "lips_open": ActuatorPhysics(tau=0.09),
    "jaw_down": ActuatorPhysics(tau=0.11, backlash=5.0, repeat_sd=1.5),
    # the neck is stiff: no wobble while it holds a pose (its commands still lag, miss and stick)
    "lean_head": ActuatorPhysics(tau=0.11, backlash=3.0, jitter=0.0, softness=1.4),
    "nod": ActuatorPhysics(tau=0.11, backlash=3.0, jitter=0.0, softness=1.4),
    "tilt_head": ActuatorPhysics(tau=0.11, backlash=3.0, jitter=0.0, softness=1.4),
}
"""Per-actuator physics of the ``simulated`` head (names as in head.toml).  An actuator missing here
(a custom head file) gets :data:`DEFAULT_PHYSICS`."""

# -- 2. drive: responses -> channels (the couplings live here) ------------------------------------------

CHANNELS: tuple[str, ...] = (
    # cut-based operations near the eyes and mouth
    "lid_upper", "lid_lower", "gaze_x", "gaze_y", "lip_part", "jaw",
    # smooth fields (one entry of FIELDS each)
    "brow_raise", "brow_draw", "brow_pull", "lid_skin", "smile", "cheek_raise", "nose_wrinkle",
    "corner_back", "lip_purse", "upper_lip_raise", "jaw_corners",
    # neck, in degrees at channel value 1 (see DeformParams)
    "yaw", "pitch", "roll",
)
CH: dict[str, int] = {name: i for i, name in enumerate(CHANNELS)}
"""The index of each channel in a channel vector."""

DRIVE: dict[str, dict[str, float]] = {
    "upper_eyelid_down": {"lid_upper": 1.0, "brow_pull": 0.6, "lip_purse": 0.10, "lip_part": 0.12},
    "eyeball_left_right": {"gaze_x": 1.0},
    "eyeball_up_down": {"gaze_y": 1.0},
    "lower_eyelid_up": {"lid_lower": 1.0, "lid_skin": 1.0, "cheek_raise": 0.15},
    "eyebrow_up": {"brow_raise": 1.0},
    "eyebrow_shrink": {"brow_draw": 1.0},
    "mouth_corner_up": {"smile": 1.0, "cheek_raise": 0.85, "lid_lower": 0.30, "lid_skin": 0.3,
                        "nose_wrinkle": 0.6},
    "mouth_corner_back": {"corner_back": 1.0, "smile": 0.08},
    "lip_shrink": {"lip_purse": 1.0},
    "lips_open": {"lip_part": 1.0, "upper_lip_raise": 1.0},
    "jaw_down": {"jaw": 1.0, "jaw_corners": 1.0},
    "lean_head": {"yaw": 1.0},
    "nod": {"pitch": 1.0},
    "tilt_head": {"roll": 1.0},
}
"""Channel value = sum over actuators of response x weight.  Diagonal-like entries are what each
actuator is for; the others are couplings (paper, Results: actuator 7 correlates with AU6, AU7 and
AU9; actuator 1 with AU1/2 and AU23/25)."""

AU_MAP: dict[str, dict[str, float]] = {
    "AU01": {"brow_raise": 0.9, "brow_draw": 0.25, "brow_pull": -0.3},
    "AU02": {"brow_raise": 1.0, "brow_pull": -0.3},
    "AU04": {"brow_draw": 1.0, "brow_pull": 0.5, "nose_wrinkle": 0.2},
    "AU05": {"brow_raise": 0.15},
    "AU06": {"cheek_raise": 1.0},
    "AU07": {"lid_lower": 1.0},
    "AU09": {"nose_wrinkle": 1.0},
    "AU10": {"upper_lip_raise": 0.3},
    "AU12": {"smile": 1.0},
    "AU14": {"corner_back": 0.6},
    "AU15": {},
    "AU17": {"lip_purse": 0.3},
    "AU20": {"corner_back": 0.8},
    "AU23": {"lip_purse": 1.0},
    "AU25": {"lip_part": 1.0, "jaw": 1.0},
    "AU26": {"jaw": 1.0},
    "AU45": {"lid_upper": 1.0},
}
"""Ground-truth AU intensities of the simulator: ``5 * clip(sum(weight * channel), 0, 1)``.

They say which FACS action each simulated muscle performs, measured from the neutral photo (made
neutral at asset time, :mod:`faceapp_head_sim.neutralize`: closed lips, relaxed corners and cheeks).  They are what the simulator *does*, not what
an AU detector would *see*; AU10 and AU15 have no muscle of their own, as on the real head."""


# -- 3. deformation -------------------------------------------------------------------------------------


@dataclass(frozen=True)
class DeformParams:
    """Geometry of the cut-based operations and of the neck (pixels of the 640x480 frame)."""

    grid_step: int = 8                 # the smooth fields live on a grid of this spacing
    rbf_smoothing: float = 2.0         # thin-plate smoothing of the fields (reduces ringing)
    lid_close: float = 0.97            # lid_upper = 1 covers this fraction of the eye opening
    lid_raise: float = 0.42            # lid_lower = 1 raises the lower lid by this fraction
    lid_band: float = 16.0             # skin above/below the eye that slides with the lid (px)
    lash_px: float = 5.0               # the lash band above the lid edge moves rigidly (keeps its width)
    lid_edge_dark: float = 0.12        # darkening of the closed lid's lash line (0..1)
    gaze_x: float = 8.0                # iris shift at gaze_x = 1 (px)
    gaze_y: float = 4.0                # iris shift at gaze_y = 1 (px)
    lip_part: float = 14.0             # lower lip drop at lip_part = 1, mouth centre (px)
    jaw_drop: float = 28.0             # chin (and lower lip) drop at jaw = 1 (px)
    jaw_fade: float = 45.0             # below the chin the drop fades out over this much neck (px)
    mouth_dark: tuple[int, int, int] = (22, 18, 34)    # inner mouth under the upper lip, BGR
    mouth_floor: tuple[int, int, int] = (52, 48, 105)  # tongue / lower mouth, just above the lower lip
    yaw_deg: float = 16.0              # lean_head at full response turns the head this much
    pitch_deg: float = 11.0            # nod at full response
    roll_deg: float = 11.0             # tilt_head at full response
    head_depth: float = 75.0           # depth of the face bump (px), used by the neck rotation
    nose_depth: float = 26.0
    nose_sigma: float = 17.0
    axis_depth: float = 70.0           # rotation axes lie this far behind the face plane (px)
    neck_below_chin: float = 55.0      # pitch and roll pivot below the chin (px)
    head_falloff: float = 0.75         # head/background blend zone, in head-ellipse radii


DEFORM = DeformParams()

# Smooth fields: channel -> list of (point, dx, dy) at channel value 1.  A point is a landmark index
# or the name of an extra point (see faceapp_head_sim.face.extra_points).  Every landmark not listed
# stays put, which keeps each field local; anchors around the head stay put too.
FIELDS: dict[str, list[tuple[int | str, float, float]]] = {
    "brow_raise": [(17, 0, -11), (18, 0, -14), (19, 0, -15), (20, 0, -15), (21, 0, -14),
                   (22, 0, -14), (23, 0, -15), (24, 0, -15), (25, 0, -14), (26, 0, -11),
                   ("forehead_l", 0, -6), ("forehead_r", 0, -6), ("forehead_c", 0, -6),
                   (37, 0, -1.5), (38, 0, -1.5), (43, 0, -1.5), (44, 0, -1.5)],
    "brow_draw": [(17, 0, 1), (18, 1.5, 2), (19, 3, 3.5), (20, 5, 5.5), (21, 7, 6.5),
                  (22, -7, 6.5), (23, -5, 5.5), (24, -3, 3.5), (25, -1.5, 2), (26, 0, 1),
                  ("glabella", 0, 2.5)],
    "brow_pull": [(17, 0, 3), (18, 0, 4), (19, 0, 5), (20, 0, 5.5), (21, 0, 6),
                  (22, 0, 6), (23, 0, 5.5), (24, 0, 5), (25, 0, 4), (26, 0, 3), ("glabella", 0, 2)],
    "lid_skin": [("under_eye_l", 0, -3), ("under_eye_r", 0, -3), ("cheek_l", 0, -1.5),
                 ("cheek_r", 0, -1.5)],
    "smile": [(48, -4, -12), (54, 4, -12), (60, -3, -9), (64, 3, -9), (49, -2, -6), (53, 2, -6),
              (50, -1, -3), (52, 1, -3), (51, 0, -2), (59, -2, -7), (55, 2, -7), (58, -1, -4),
              (56, 1, -4), (57, 0, -3), (67, -1, -4), (66, 0, -3), (65, 1, -4), (61, -1, -3),
              (62, 0, -2), (63, 1, -3), ("nasolabial_l", -3, -6), ("nasolabial_r", 3, -6)],
    "cheek_raise": [("cheek_l", 0, -8), ("cheek_r", 0, -8), ("under_eye_l", 0, -3),
                    ("under_eye_r", 0, -3), (1, 0, -2), (2, 0, -3), (3, 0, -2), (15, 0, -2),
                    (14, 0, -3), (13, 0, -2), ("nasolabial_l", -1, -4), ("nasolabial_r", 1, -4)],
    "nose_wrinkle": [(31, -1.5, -4), (32, -0.5, -3.5), (33, 0, -3), (34, 0.5, -3.5), (35, 1.5, -4),
                     (30, 0, -2), (29, 0, -1), (21, 1, 2.5), (22, -1, 2.5), ("glabella", 0, 1.5)],
    "corner_back": [(48, -11, 1), (54, 11, 1), (60, -8, 0.5), (64, 8, 0.5), (49, -5, 0.5),
                    (53, 5, 0.5), (59, -5, -0.5), (55, 5, -0.5), (50, -2, 1), (52, 2, 1),
                    (58, -2, -1), (56, 2, -1), (51, 0, 1), (57, 0, -1), (61, -3, 0.5),
                    (63, 3, 0.5), (67, -3, -0.5), (65, 3, -0.5),
                    ("nasolabial_l", -4, 0), ("nasolabial_r", 4, 0)],
    "lip_purse": [(48, 9, 1), (54, -9, 1), (60, 6, 0.5), (64, -6, 0.5), (49, 5, 2), (53, -5, 2),
                  (50, 2, 2.5), (52, -2, 2.5), (51, 0, 2.5), (59, 5, -1.5), (55, -5, -1.5),
                  (58, 2, -2.5), (56, -2, -2.5), (57, 0, -3), (61, 2, 1.5), (62, 0, 1.5),
                  (63, -2, 1.5), (67, 2, -1), (66, 0, -1), (65, -2, -1)],
    "upper_lip_raise": [(49, 0, -2), (50, 0, -4), (51, 0, -4.5), (52, 0, -4), (53, 0, -2),
                        (61, 0, -3), (62, 0, -3.5), (63, 0, -3)],
    "jaw_corners": [(48, -1, 6), (54, 1, 6), (60, 0, 4), (64, 0, 4), (59, 0, 3), (55, 0, 3),
                    (49, 0, 1), (53, 0, 1)],
}

# -- 4. camera ------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class CameraParams:
    """The simulated webcam."""

    width: int = 640
    height: int = 480
    fps: float = 30.0
    noise: float = 2.0            # sensor noise, standard deviation in grey levels
    flicker: float = 0.012        # relative brightness flicker amplitude
    flicker_hz: float = 0.7       # slow lighting drift frequency
    focal_px: float = 500.0       # pinhole focal length (OpenFace's default fx for 640x480)
    mm_per_px: float = 0.58       # scale of the face at its distance (63 mm pupils ~ 109 px)


CAMERA = CameraParams()

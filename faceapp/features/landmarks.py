"""The 68-point landmark layout (iBUG 300-W, shared by dlib and OpenFace): named index groups.

Indices are 0-based (OpenFace's ``x_0..x_67``).  Every module that picks landmarks by face part (the
feature kinds, the dlib68 extractor, the simulated head, the camera overlay) takes its indices from
here, so a part is spelled out once and two modules cannot disagree about where the lips start.
"Right" and "left" are the subject's: the right eye (36-41) is on the image's left.

==================  =======  ==========================================================================
group               indices  points
==================  =======  ==========================================================================
``JAW``             0-16     face outline from the right temple (0) round the chin (8) to the left (16)
``RIGHT_BROW``      17-21    outer end (17) to inner end (21)
``LEFT_BROW``       22-26    inner end (22) to outer end (26)
``NOSE_BRIDGE``     27-30    nasion (27) down to the nose tip (30)
``LOWER_NOSE``      31-35    right ala (31), subnasale (33), left ala (35)
``RIGHT_EYE``       36-41    outer corner 36, upper lid 37-38, inner corner 39, lower lid 40-41
``LEFT_EYE``        42-47    inner corner 42, upper lid 43-44, outer corner 45, lower lid 46-47
``OUTER_LIPS``      48-59    corners 48 and 54, upper lip 49-53, lower lip 55-59
``INNER_LIPS``      60-67    corners 60 and 64, upper 61-63, lower 65-67
==================  =======  ==========================================================================

The nine parts cover 0-67 once each, in this order (:data:`PARTS`).  Unions and finer groups
follow; a group is a tuple of ints, so ``points[list(GROUP)]`` picks it from an ``(68, k)`` array.
"""
from __future__ import annotations

N_POINTS = 68

JAW: tuple[int, ...] = tuple(range(0, 17))
RIGHT_BROW: tuple[int, ...] = tuple(range(17, 22))
LEFT_BROW: tuple[int, ...] = tuple(range(22, 27))
NOSE_BRIDGE: tuple[int, ...] = tuple(range(27, 31))
LOWER_NOSE: tuple[int, ...] = tuple(range(31, 36))
RIGHT_EYE: tuple[int, ...] = tuple(range(36, 42))
LEFT_EYE: tuple[int, ...] = tuple(range(42, 48))
OUTER_LIPS: tuple[int, ...] = tuple(range(48, 60))
INNER_LIPS: tuple[int, ...] = tuple(range(60, 68))

PARTS: dict[str, tuple[int, ...]] = {
    "jaw": JAW,
    "right_brow": RIGHT_BROW,
    "left_brow": LEFT_BROW,
    "nose_bridge": NOSE_BRIDGE,
    "lower_nose": LOWER_NOSE,
    "right_eye": RIGHT_EYE,
    "left_eye": LEFT_EYE,
    "outer_lips": OUTER_LIPS,
    "inner_lips": INNER_LIPS,
}
"""The nine parts in index order; together they are 0..67, each index once."""

# -- unions ---------------------------------------------------------------------------------------------
BROWS: tuple[int, ...] = RIGHT_BROW + LEFT_BROW
NOSE: tuple[int, ...] = NOSE_BRIDGE + LOWER_NOSE
EYES: tuple[int, ...] = RIGHT_EYE + LEFT_EYE
MOUTH: tuple[int, ...] = OUTER_LIPS + INNER_LIPS

# -- finer groups and single points ---------------------------------------------------------------------
CHIN_POINT = 8
"""Menton, the lowest point of the chin."""
CHIN: tuple[int, ...] = (6, 7, 8, 9, 10)
NOSE_TIP = 30
INNER_BROWS: tuple[int, ...] = (20, 21, 22, 23)
UPPER_LIDS: tuple[int, ...] = (37, 38, 43, 44)
LOWER_LIDS: tuple[int, ...] = (40, 41, 46, 47)
EYE_CORNERS: tuple[int, ...] = (36, 39, 42, 45)
"""Right outer, right inner, left inner, left outer."""
OUTER_EYE_CORNERS: tuple[int, int] = (36, 45)
"""Their distance is the inter-ocular distance (IOD) that normalises sizes and errors."""
MOUTH_CORNERS: tuple[int, ...] = (48, 54, 60, 64)
"""Outer right, outer left, inner right, inner left."""
UPPER_LIP: tuple[int, ...] = (49, 50, 51, 52, 53, 61, 62, 63)
LOWER_LIP: tuple[int, ...] = (55, 56, 57, 58, 59, 65, 66, 67)

STABLE: tuple[int, ...] = (JAW[0], JAW[-1], *NOSE_BRIDGE, 31, 33, 35, *EYE_CORNERS)
"""Points an expression hardly moves: the temples, the nose and the four eye corners (no brows,
lids, lips or chin).  A face is located and aligned by these (the dlib68 tracking box, the
appearance crop)."""

"""The servo prototype of Auflem et al. 2022 ("Facing the FACS"): symmetric nose, eyebrow and cheek
servos on a Pololu Maestro, plus eyelids.  The right-hand servos mirror the left ones, so a
random-motion dataset learns three values, as in the original study."""
from __future__ import annotations

import faceapp
from faceapp.hardware.head import head_resource


@faceapp.hookimpl
def faceapp_heads():
    return [head_resource(__name__, "head.toml")]

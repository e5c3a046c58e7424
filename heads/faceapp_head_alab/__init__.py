"""The A-Lab android head of Heisler & Becker-Asano (HRI 2024): 14 pneumatic actuators, 0-255 over
RS485.  The vendor's frame layout is not public, so ``head.toml`` describes it with the configurable
``frame`` transport; adjust ``[transport.frame]`` to your controller."""
from __future__ import annotations

import faceapp
from faceapp.hardware.head import head_resource


@faceapp.hookimpl
def faceapp_heads():
    return [head_resource(__name__, "head.toml")]

"""The simulated android head: the embedded default head of faceapp.

A photo-real face (NASA portrait of Eileen Collins, public domain; see PROVENANCE.md) moved by the
alab-android's 14 actuators through a pneumatic-like physics model, filmed by a simulated webcam.
This package contributes, through the ``faceapp`` entry-point group like any plugin:

- head ``simulated`` (``head.toml``: ``[transport] kind = "sim"``, ``[head] camera = "sim"``, and
  the actuators of the alab-android head file);
- transport ``sim`` (:mod:`.transport`): commands go to a :class:`~.world.SimWorld`;
- frame source ``sim`` (:mod:`.camera`): renders that world, optionally with a stale buffer;
- frame source ``sim-person`` (:mod:`.person`): a second simulated person with known actuator
  values and a face geometry of its own, for measuring mirror mode;
- extractor ``sim`` (:mod:`.extractor`): the ground truth carried by simulated frames.

All parameters (physics, couplings, deformation, camera) are in :mod:`.params`.
"""
from __future__ import annotations

import tomllib
from importlib.resources import files

import faceapp
from faceapp.hardware.head import Head, head_from_dict, head_resource


def simulated_head() -> Head:
    """Head ``simulated``: this package's head and transport tables with the alab-android head
    file's actuators, read from that file rather than copied, so the two layouts cannot drift."""
    data = tomllib.loads((files(__name__) / "head.toml").read_text(encoding="utf-8"))
    data["actuators"] = head_resource("faceapp_head_alab", "head.toml").to_dict()["actuators"]
    return head_from_dict(data, source=f"{__name__}/head.toml")


@faceapp.hookimpl
def faceapp_heads():
    return [simulated_head()]


@faceapp.hookimpl
def faceapp_transports():
    from .transport import KIND

    return [KIND]


@faceapp.hookimpl
def faceapp_frame_sources():
    from .camera import KIND
    from .person import KIND as PERSON

    return [KIND, PERSON]


@faceapp.hookimpl
def faceapp_feature_extractors():
    from .extractor import KIND

    return [KIND]

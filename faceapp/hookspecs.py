"""Hook specifications of the ``faceapp`` plugin system.

Every hook returns a *list* of contributions; the core gathers them into one registry per kind
(:mod:`faceapp.plugins`), keyed by each contribution's ``name``.  A name contributed twice is refused
with a message naming both packages.  Hooks take no arguments: they are called once, when the
registries are first built, so a contribution must be cheap to create (open devices and load models
lazily, in the contribution's ``open``/``create``/``build`` method).
"""
from __future__ import annotations

import pluggy

hookspec = pluggy.HookspecMarker("faceapp")


@hookspec
def faceapp_heads() -> list:
    """Return head descriptions (:class:`faceapp.hardware.head.Head`), usually parsed from TOML files
    shipped as package data with :func:`faceapp.hardware.head.load_head_file`.

    Called when the head registry is built.  Head files in the user's config folder
    (:func:`faceapp.util.paths.user_heads_dir`) are added by the core after the plugins.
    """


@hookspec
def faceapp_transports() -> list:
    """Return transport kinds (:class:`faceapp.hardware.transport.TransportKind`): how commanded actuator
    values reach a head (``null``, ``frame``, ``maestro``, ``sim``, ...).

    A head file names its transport kind in ``[transport] kind``; the kind's ``open(head, port)``
    creates the live :class:`faceapp.hardware.transport.Transport`.
    """


@hookspec
def faceapp_frame_sources() -> list:
    """Return camera kinds (:class:`faceapp.hardware.camera.FrameSourceKind`): ``opencv`` (device index or
    video file), ``images`` (a folder), ``sim`` (the simulated head's camera), ...

    The kind whose ``accepts(spec)`` is true for a ``--camera`` spec opens it.
    """


@hookspec
def faceapp_feature_extractors() -> list:
    """Return feature extractor kinds (:class:`faceapp.features.extractor.ExtractorKind`) such as
    ``dlib68``, ``openface`` and ``sim``; ``create()`` builds a fresh, stateful extractor.
    """


@hookspec
def faceapp_regressors() -> list:
    """Return regressor kinds (:class:`faceapp.learn.regressor.RegressorKind`): factories of
    scikit-learn pipelines that map a feature vector to all learned actuator values.
    """

"""The built-in feature kinds, as a plugin (entry point ``faceapp_features``).

They are registered through the ``faceapp`` entry-point group like any third-party kind, so the core
has no list of kinds: training, evaluation and model files find ``aus``, ``landmarks``, ``distances``
(:mod:`faceapp.features.kinds`) and ``appearance`` (:mod:`faceapp.features.appearance`) in the
feature-kind registry, where a plugin's kind would be too.
"""
from __future__ import annotations

import faceapp
from faceapp.features.appearance import AppearanceKind
from faceapp.features.kinds import FEATURE_KINDS, FeatureKind


@faceapp.hookimpl
def faceapp_feature_kinds() -> list[FeatureKind]:
    return [*FEATURE_KINDS.values(), AppearanceKind()]

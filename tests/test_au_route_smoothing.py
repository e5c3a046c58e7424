"""The default smoothing (``auto``, issue 20): a blendshape source, which its tracker has filtered
already, gets no second low-pass; everything else keeps the one-euro filter.  Short mirrors on
the simulated head (virtual clock, deterministic)."""
from __future__ import annotations

import numpy as np
import pytest

from au_route_fixtures import BlendshapeArraySource, open_blendshape_loop, tiny_au_mirror_model
from faceapp.data.observation import BLENDSHAPE_NAMES
from faceapp.learn.modelfile import load_model, save_model
from faceapp.live.au_route import AuRoute, make_route
from faceapp.live.mirror_settings import SMOOTHING, MirrorSettings
from faceapp.live.smoothing import OneEuro, make_smoother, resolve_smoothing
from faceapp.util.errors import UserError


@pytest.fixture(scope="module")
def model(tmp_path_factory):
    est, meta = tiny_au_mirror_model(60, seed=11)
    return load_model(save_model(tmp_path_factory.mktemp("au") / "au.faceapp", est, meta))


def _jaw_step(n_closed: int = 40, n_open: int = 40, level: float = 0.8) -> np.ndarray:
    shapes = np.zeros((n_closed + n_open, len(BLENDSHAPE_NAMES)))
    shapes[n_closed:, BLENDSHAPE_NAMES.index("JawOpen")] = level
    return shapes


def _jaw_commands(loop) -> np.ndarray:
    j = loop.head.index("jaw_down")
    return np.array([r.command[j] for r in loop.frames()])


class _UnfilteredBlendshapes(BlendshapeArraySource):
    prefiltered = False        # e.g. a webcam tracker that sends its raw per-frame estimates


def test_auto_is_the_default_and_resolves_by_source():
    assert SMOOTHING.default == "auto" and MirrorSettings().smoothing == "auto"
    assert resolve_smoothing("auto", prefiltered=True) == "none"
    assert resolve_smoothing("auto", prefiltered=False) == "one-euro"
    assert resolve_smoothing("ema", prefiltered=True) == "ema"          # an explicit choice is kept
    assert make_smoother("auto", prefiltered=True).name == "auto: none"
    chosen = make_smoother("auto", min_cutoff=2.0, beta=0.02)
    assert isinstance(chosen, OneEuro) and chosen.name == "auto: one-euro"
    assert (chosen.min_cutoff, chosen.beta) == (2.0, 0.02)               # its parameters reach it
    x = np.array([10.0, 200.0])
    assert np.array_equal(make_smoother("auto", prefiltered=True)(x, 0.0), x)
    with pytest.raises(ValueError, match="unknown smoothing"):
        make_smoother("bogus")
    with pytest.raises(UserError):
        MirrorSettings(smoothing="bogus").check()


def test_which_sources_count_as_prefiltered(model):
    blend = BlendshapeArraySource(np.zeros((1, len(BLENDSHAPE_NAMES))))
    assert make_route("auto", model, blend).prefiltered                     # ARKit: filtered on the phone
    assert not make_route("auto", model, _UnfilteredBlendshapes(blend.shapes)).prefiltered   # the source says so
    assert not AuRoute(model, "aus").prefiltered                            # AUs are estimated frame by frame
    assert make_route("auto", model, blend).state()["prefiltered"] is True


def test_default_mirror_of_a_blendshape_source_adds_no_lag(model):
    """A JawOpen step: with the default smoothing the jaw command is at its new value on the frame
    of the step (as with --smoothing none), where the one-euro filter takes frames to get there."""
    shapes = _jaw_step()
    auto_loop = open_blendshape_loop(model, shapes)
    auto = _jaw_commands(auto_loop)
    raw = _jaw_commands(open_blendshape_loop(model, shapes, MirrorSettings(smoothing="none")))
    euro = _jaw_commands(open_blendshape_loop(model, shapes, MirrorSettings(smoothing="one-euro")))
    assert auto_loop.summary()["smoothing"] == "auto: none"
    np.testing.assert_array_equal(auto, raw)
    closed, opened = raw[35], raw[-1]
    assert opened > closed + 40                                             # the step moves the jaw
    assert auto[40] == pytest.approx(opened, abs=1e-6)
    assert opened - euro[40] > 0.1 * (opened - closed)                      # the filter's lag


def test_a_source_that_is_not_prefiltered_keeps_the_one_euro_filter(model):
    shapes = _jaw_step()
    from faceapp.hardware.rig import open_transport
    from faceapp.learn.modelfile import trained_head
    from faceapp.live.mirror import MirrorLoop
    from faceapp.plugins import registries
    from faceapp.util.clock import VirtualClock

    def loop_of(settings):
        reg = registries()
        head, _ = trained_head(model.meta, reg)
        transport = open_transport(head, reg=reg, clock=VirtualClock())
        return MirrorLoop(model, head, transport, _UnfilteredBlendshapes(shapes), None, settings,
                          clock=transport.clock, robot_view=transport.observe)

    auto_loop = loop_of(MirrorSettings())
    auto = _jaw_commands(auto_loop)
    euro = _jaw_commands(loop_of(MirrorSettings(smoothing="one-euro")))
    assert auto_loop.summary()["smoothing"] == "auto: one-euro"
    np.testing.assert_allclose(auto, euro)

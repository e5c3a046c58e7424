"""The recording schedule: counts, ratios, limits, learn flags, interpolation, seeds, Sobol."""
from __future__ import annotations

import numpy as np
import pytest

from faceapp.util.errors import UserError
from faceapp.hardware.head import parse_head
from faceapp.plugins import build_registries
from faceapp.data.schedule import ScheduleParams, estimate_seconds, make_schedule, neutral_counts


@pytest.fixture(scope="module")
def alab():
    return build_registries().heads.get("alab-android")


def test_default_protocol_is_18000_frames(alab):
    s = make_schedule(alab)
    c = s.counts()
    assert c["steps_by_kind"] == {"neutral": 1500, "interp": 4000, "random": 500}
    assert c["frames_by_kind"] == {"neutral": 10500, "interp": 4000, "random": 3500}
    assert s.total_frames == 18000
    assert c["neutral_share_of_holds"] == pytest.approx(0.75)


def test_pattern_neutral_x3_interp_random_interp(alab):
    s = make_schedule(alab, random_frames=3)
    kinds = [st.kind for st in s.steps]
    cycle = ["neutral"] * 3 + ["interp"] * 4 + ["random"] + ["interp"] * 4
    assert kinds == cycle * 3
    assert [st.frames for st in s.steps[:12]] == [7, 7, 7, 1, 1, 1, 1, 7, 1, 1, 1, 1]
    # rows: each step starts where the previous one ended
    rows = np.cumsum([0] + [st.frames for st in s.steps])[:-1]
    assert [st.row for st in s.steps] == rows.tolist()


def test_interpolation_goes_there_and_back_in_even_steps(alab):
    s = make_schedule(alab, random_frames=1, integer=False)
    n, r = alab.neutral, s.steps[7].values
    there = np.array([st.values for st in s.steps[3:7]])
    back = np.array([st.values for st in s.steps[8:12]])
    for j, f in enumerate([0.2, 0.4, 0.6, 0.8]):
        np.testing.assert_allclose(there[j], n + (r - n) * f)
    np.testing.assert_allclose(back, there[::-1])


@pytest.mark.parametrize("ratio,random_frames,expected", [(0.75, 10, 30), (0.5, 10, 10), (0.0, 10, 0),
                                                           (0.8, 10, 40), (0.6, 4, 6)])
def test_neutral_ratio_parameter(alab, ratio, random_frames, expected):
    s = make_schedule(alab, random_frames=random_frames, neutral_ratio=ratio)
    c = s.counts()["steps_by_kind"]
    assert c["random"] == random_frames
    assert c["neutral"] == expected
    assert sum(neutral_counts(random_frames, ratio)) == expected
    # spread evenly: no cycle has more than one neutral hold above any other
    ks = neutral_counts(random_frames, ratio)
    assert max(ks) - min(ks) <= 1


@pytest.mark.parametrize("sampler", ["uniform", "sobol"])
def test_limits_learn_flags_and_integers(alab, sampler):
    s = make_schedule(alab, random_frames=400, sampler=sampler, seed=3)
    v = s.values
    assert (v >= alab.mins).all() and (v <= alab.maxs).all()
    learned = np.array([a.learn for a in alab.actuators])
    np.testing.assert_array_equal(v[:, ~learned], np.tile(alab.neutral[~learned], (len(s), 1)))
    # 0-255 limits are whole numbers, so every command is a whole number (the head takes bytes)
    assert np.array_equal(v, np.round(v))
    rand = np.array([st.values for st in s.steps if st.kind == "random"])[:, learned]
    # uniform over 0..255: both ends reachable in 400 x 9 draws, mean near 127.5
    assert rand.min() <= 2 and rand.max() >= 253
    assert abs(rand.mean() - 127.5) < 6


def test_sobol_covers_more_evenly_than_uniform(alab):
    def worst_gap(sampler):
        s = make_schedule(alab, random_frames=256, sampler=sampler, seed=1)
        rand = np.array([st.values for st in s.steps if st.kind == "random"])[:, [a.learn for a in alab.actuators]]
        # per actuator: count in 8 equal bins; Sobol's 1-D projections are nearly perfectly balanced
        counts = np.stack([np.histogram(col, bins=8, range=(0, 256))[0] for col in rand.T])
        return np.abs(counts - 32).max()

    assert worst_gap("sobol") < worst_gap("uniform")
    assert worst_gap("sobol") <= 2


def test_seeded_and_reproducible(alab):
    a = make_schedule(alab, random_frames=20, seed=5).values
    b = make_schedule(alab, random_frames=20, seed=5).values
    c = make_schedule(alab, random_frames=20, seed=6).values
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, c)


def test_float_heads_get_floats_and_mirrors_follow():
    head = parse_head("""
[head]
name = "servo"
[[actuators]]
name = "a"
channel = 0
min = -1.5
max = 1.5
neutral = 0.0
learn = true
[[actuators]]
name = "b"
channel = 1
min = 0
max = 100
neutral = 100
mirror = "a"
mirror_invert = true
[[actuators]]
name = "c"
channel = 2
min = 0
max = 10
neutral = 5
""")
    s = make_schedule(head, random_frames=50)
    v = s.values
    assert not np.array_equal(v[:, 0], np.round(v[:, 0]))  # floats on a non-integer range
    assert (v[:, 0] >= -1.5).all() and (v[:, 0] <= 1.5).all()
    np.testing.assert_allclose(v[:, 1], np.round(100 - (v[:, 0] + 1.5) / 3 * 100))  # mirror follows
    assert (v[:, 2] == 5).all()


def test_bad_parameters_are_user_errors(alab):
    """Messages name the parameter as declared (label, unit), not a command-line flag."""
    for kw, message in [({"random_frames": 0}, "random poses must be >= 1, got 0"),
                        ({"neutral_ratio": 1.0}, "neutral ratio must be < 1, got 1"),
                        ({"interp_steps": -1}, "interpolation steps must be >= 0 frames, got -1"),
                        ({"hold_frames": 0}, "hold length must be >= 1 frames, got 0"),
                        ({"seed": 1.5}, "seed must be an integer, got 1.5"),
                        ({"sampler": "halton"}, "sampler must be one of uniform, sobol, got 'halton'")]:
        with pytest.raises(UserError) as err:
            make_schedule(alab, **kw)
        assert str(err.value) == message
        assert "--" not in str(err.value)


def test_schedule_params_take_their_defaults_from_the_declarations():
    from faceapp.data.schedule import SCHEDULE_PARAMS

    params = ScheduleParams()
    assert {p.name: getattr(params, p.name) for p in SCHEDULE_PARAMS} == {
        "random_frames": 500, "neutral_ratio": 0.75, "interp_steps": 4, "hold_frames": 7, "seed": 0,
        "sampler": "uniform"}


def test_head_without_learned_actuators_is_refused():
    head = parse_head('[head]\nname = "x"\n[[actuators]]\nname = "a"\nchannel = 0\nmin = 0\nmax = 1\nneutral = 0\n')
    with pytest.raises(UserError, match="learn = true"):
        make_schedule(head, random_frames=2)


def test_locate_and_estimate(alab):
    s = make_schedule(alab, random_frames=2)
    assert s.locate(0) == (0, 0)
    assert s.locate(8) == (1, 1)
    assert s.locate(21) == (3, 0)  # first interpolation frame after 3 x 7 neutral frames
    assert s.locate(25) == (7, 0)  # the random hold
    assert estimate_seconds(s, 0.25, 30.0) == pytest.approx(len(s) * 0.25 + s.total_frames / 30.0)
    assert ScheduleParams.from_dict(s.params.to_dict()) == s.params

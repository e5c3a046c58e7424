"""The safety stage on its own: random hostile streams on virtual time (no Qt, no transport)."""
from __future__ import annotations

import math

import numpy as np
import pytest

from faceapp.hardware.safety import Condition, PreventRule, SafetySettings, SafetyStage, parse_safety

NAMES = ["jaw_down", "lip_shrink", "brow"]
MINS = np.array([0.0, 0.0, 0.0])
MAXS = np.array([255.0, 255.0, 255.0])
NEUTRAL = np.array([0.0, 50.0, 128.0])
SPEED = (600.0, 400.0, 1000.0)
RULE = PreventRule(Condition("jaw_down", ">", 200.0), (Condition("lip_shrink", "<=", 100.0),))


def stage(**kw) -> SafetyStage:
    settings = SafetySettings(max_speed=SPEED, max_accel=kw.pop("accel", (math.inf,) * 3), prevent=(RULE,), **kw)
    s = SafetyStage(NAMES, MINS, MAXS, NEUTRAL, settings, interval=1 / 30)
    s.start_from(NEUTRAL, now=0.0)
    return s


def hostile_stream(rng: np.random.Generator, n: int) -> list[np.ndarray]:
    out = []
    for _ in range(n):
        v = rng.choice([0.0, 255.0], size=3) if rng.random() < 0.5 else rng.uniform(-1e6, 1e6, size=3)
        v[rng.random(3) < 0.15] = np.nan
        v[rng.random(3) < 0.05] = np.inf
        out.append(v)
    return out


@pytest.mark.parametrize("seed", range(5))
def test_random_streams_stay_in_limits_speed_and_rules(seed):
    rng = np.random.default_rng(seed)
    s = stage()
    t, last = 0.0, NEUTRAL.copy()
    for values in hostile_stream(rng, 400):
        s.command(values, t)
        dt = float(rng.choice([0.003, 1 / 30, 0.05, 0.2]))
        t += dt
        out = s.step(t)
        assert np.all(out >= MINS) and np.all(out <= MAXS)
        # never faster than max_speed for the time that passed (and never more than one interval's worth)
        allowed = np.asarray(SPEED) * min(dt, 1 / 30) + 1e-9
        assert np.all(np.abs(out - last) <= allowed), (out, last, dt)
        if out[0] > 200:
            assert out[1] <= 100 + 1e-9
        last = out


def test_converges_to_last_pose_and_nan_holds():
    s = stage()
    s.command([150, 90, 255], 0.0)
    s.command([np.nan, np.inf, np.nan], 0.01)   # holds the previous target
    t = 0.0
    for _ in range(200):
        t += 1 / 30
        out = s.step(t)
    assert np.allclose(out, [150, 90, 255])
    assert s.converged()


def test_prevent_rule_on_target_and_ramp_waits_at_boundary():
    s = stage()
    s.start_from([0, 250, 128], now=0.0)
    s.command([255, 250, 128], 0.0)              # jaw wide open asks for lips <= 100
    assert s.target[1] == 100
    t, seen = 0.0, []
    for _ in range(100):
        t += 1 / 30
        seen.append(s.step(t))
    seen = np.array(seen)
    assert np.all((seen[:, 0] <= 200) | (seen[:, 1] <= 100))
    assert np.allclose(seen[-1], [255, 100, 128])


def test_acceleration_limit_ramps_speed_up():
    s = stage(accel=(1000.0, math.inf, math.inf))
    s.command([255, 50, 128], 0.0)
    steps, t, last = [], 0.0, 0.0
    for _ in range(60):
        t += 1 / 30
        out = s.step(t)
        steps.append(out[0] - last)
        last = out[0]
    assert steps[0] < steps[3] <= 600 / 30 + 1e-9      # speeds up gradually
    assert np.all(np.diff(steps[:4]) <= 1000 / 30 / 30 + 1e-9)
    assert math.isclose(last, 255)


def test_watchdog_fires_only_when_armed_and_stream_stops():
    s = stage(watchdog_s=0.5)
    s.command([200, 50, 200], 0.0)
    for k in range(1, 31):                        # 1 s with no new command, not armed
        s.step(k / 30)
    assert np.allclose(s.last_out, [200, 50, 200])
    s.arm_watchdog()
    s.command([200, 50, 200], 1.0)
    assert s.next_due(1.0) == pytest.approx(1.5)
    for k in range(1, 14):                        # 0.43 s: not yet
        s.step(1.0 + k / 30)
    assert not s.watchdog_fired
    for k in range(14, 60):
        s.step(1.0 + k / 30)
    assert s.watchdog_fired and np.allclose(s.last_out, NEUTRAL)


def test_hold_limit_eases_back_and_caps():
    s = stage(hold_limit_s=2.0, hold_band=0.95, hold_back=0.8)
    t = 0.0
    s.command([255, 50, 128], t)
    while t < 1.9:
        t += 1 / 30
        s.step(t)
    assert s.last_out[0] == 255 and not s.hold_fired
    while t < 3.0:
        t += 1 / 30
        s.command([255, 50, 128], t)              # the producer keeps asking for the end stop
        s.step(t)
    assert s.hold_fired == ["jaw_down"]
    assert s.last_out[0] == pytest.approx(0.8 * 255)


def test_first_pose_without_history_goes_out_directly():
    s = stage()
    s.start_from(None)
    s.command([255, 50, 128], 0.0)
    assert np.allclose(s.step(0.0), [255, 50, 128])


def test_parse_reports_field_paths():
    acts = [{"name": n} for n in NAMES]
    settings, problems = parse_safety({"max_speed": -1, "watchdog_s": math.inf,
                                       "prevent": [{"when": "jaw > 3", "limit": ["lip_shrink < 5"]}]},
                                      acts, NAMES, [255.0] * 3)
    assert settings is None
    paths = dict(problems)
    assert "safety.max_speed" in paths and "safety.watchdog_s" in paths
    assert "names no actuator" in paths["safety.prevent[0].when"]
    assert "operator" in paths["safety.prevent[0].limit[0]"]
    ok, problems = parse_safety({"prevent": [{"when": "jaw_down > 200", "limit": "lip_shrink <= 100"}]},
                                acts, NAMES, [255.0] * 3)
    assert not problems and ok.prevent == (RULE,) and ok.max_speed == (1020.0,) * 3

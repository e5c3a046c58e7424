"""faceapp.util.params: one declaration per parameter gives the checks, the argparse options and a form's
ranges; messages name the parameter (label, unit), never a command-line flag."""
from __future__ import annotations

import argparse

import numpy as np
import pytest

from faceapp.util.errors import UserError
from faceapp.util.params import Param, add_arguments, check_values, defaults, values_from_args

SETTLE = Param("settle", float, 0.25, vmin=0, vmax=3600, vmax_open=True, unit="s", label="settle time",
               help="seconds to wait")
FRAMES = Param("random_frames", int, 500, vmin=1, label="random poses", help="random poses")
QUALITY = Param("jpeg_quality", int, 95, vmin=1, vmax=100, label="JPEG quality", metavar="Q", help="JPEG quality")
SAMPLER = Param("sampler", str, "uniform", choices=("uniform", "sobol"), flag="--sobol", switch="sobol",
                help="draw from a Sobol sequence")
MODE = Param("mode", str, "fast", choices=("fast", "exact"), help="how")
SMOOTH = Param("smooth", bool, True, help="smooth the output")
HIDDEN = Param("png_compression", int, 1, vmin=0, vmax=9, cli=False)
ALL = (SETTLE, FRAMES, QUALITY, SAMPLER, MODE, SMOOTH, HIDDEN)


def message(param: Param, value) -> str:
    with pytest.raises(UserError) as err:
        param.check(value)
    return str(err.value)


def test_derived_label_and_flag():
    p = Param("hold_frames", int, 7)
    assert p.label == "hold frames" and p.flag == "--hold-frames"
    assert SAMPLER.flag == "--sobol" and SETTLE.label == "settle time"


def test_messages_name_the_parameter_and_its_unit():
    assert message(SETTLE, -1) == "settle time must be >= 0 s, got -1"
    assert message(SETTLE, -1.5) == "settle time must be >= 0 s, got -1.5"
    assert message(SETTLE, 3600) == "settle time must be < 3600 s, got 3600"
    assert message(SETTLE, float("nan")) == "settle time must be a finite number, got nan"
    assert message(SETTLE, "1") == "settle time must be a finite number, got '1'"
    assert message(QUALITY, 101) == "JPEG quality must be <= 100, got 101"
    assert message(FRAMES, 2.0) == "random poses must be an integer, got 2.0"
    assert message(FRAMES, True) == "random poses must be an integer, got True"
    assert message(SAMPLER, "halton") == "sampler must be one of uniform, sobol, got 'halton'"
    assert message(SMOOTH, 1) == "smooth must be true or false, got 1"
    for p, bad in [(SETTLE, -1), (FRAMES, 0), (QUALITY, 0), (SAMPLER, "x")]:
        assert "--" not in message(p, bad)


def test_good_values_pass_unchanged():
    assert SETTLE.check(0) == 0 and SETTLE.check(0.25) == 0.25
    assert FRAMES.check(np.int64(3)) == 3 and QUALITY.check(100) == 100
    assert SAMPLER.check("sobol") == "sobol" and SMOOTH.check(False) is False


def test_coerce_and_parse_text_from_a_form():
    assert FRAMES.coerce(" 12 ") == 12 and FRAMES.coerce(12.0) == 12
    assert SETTLE.coerce("0.5") == 0.5 and SETTLE.coerce(1) == 1.0
    assert SMOOTH.coerce("off") is False and SMOOTH.coerce("Yes") is True
    with pytest.raises(UserError, match="random poses must be an integer, got 'many'"):
        FRAMES.coerce("many")
    with pytest.raises(UserError, match="smooth must be true or false, got 'maybe'"):
        SMOOTH.coerce("maybe")
    with pytest.raises(UserError, match=r"JPEG quality must be <= 100, got 150"):
        QUALITY.parse("150")


def test_a_declaration_with_a_bad_default_is_a_programming_error():
    with pytest.raises(UserError):
        Param("x", int, 0, vmin=1)
    with pytest.raises(TypeError):
        Param("x", list, [])


def test_sets_of_parameters():
    assert defaults([FRAMES, SAMPLER]) == {"random_frames": 500, "sampler": "uniform"}
    assert check_values(ALL, {"settle": 1.0}) == {"settle": 1.0}
    with pytest.raises(UserError, match="settle time"):
        check_values(ALL, {"settle": -2.0})
    with pytest.raises(KeyError):
        check_values(ALL, {"nope": 1})


def parser(defaults_none: bool = True) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="t", exit_on_error=False)
    add_arguments(p, ALL, defaults_none=defaults_none)
    return p


def test_argparse_options_come_from_the_declarations():
    p = parser()
    args = p.parse_args([])
    assert all(getattr(args, name) is None for name in ("settle", "random_frames", "jpeg_quality", "sampler",
                                                        "mode", "smooth"))
    assert not hasattr(args, "png_compression")  # cli=False
    assert values_from_args(args, ALL) == {}
    args = p.parse_args(["--settle", "0.5", "--random-frames", "3", "--sobol", "--mode", "exact", "--no-smooth"])
    assert values_from_args(args, ALL) == {"settle": 0.5, "random_frames": 3, "sampler": "sobol", "mode": "exact",
                                           "smooth": False}
    assert isinstance(args.random_frames, int)
    args = parser(defaults_none=False).parse_args([])
    assert (args.settle, args.random_frames, args.sampler, args.smooth) == (0.25, 500, "uniform", True)
    text = p.format_help()
    assert "--random-frames N" in text and "--settle X" in text and "--jpeg-quality Q" in text
    assert "random poses (default 500)" in text and "JPEG quality (default 95)" in text
    assert "--sobol " in text and "draw from a Sobol sequence" in text


def test_argparse_refuses_an_out_of_range_value_naming_flag_and_parameter():
    with pytest.raises(argparse.ArgumentError) as err:
        parser().parse_args(["--jpeg-quality", "101"])
    assert "--jpeg-quality" in str(err.value) and "JPEG quality must be <= 100, got 101" in str(err.value)
    with pytest.raises(argparse.ArgumentError, match="settle time must be >= 0 s, got -1"):
        parser().parse_args(["--settle=-1"])
    with pytest.raises(argparse.ArgumentError, match="random poses must be an integer, got 'x'"):
        parser().parse_args(["--random-frames", "x"])


def test_the_recording_parameters_are_declared_once_with_todays_defaults():
    from faceapp.data.record import RECORD_PARAMS, RecordSettings
    from faceapp.data.schedule import SCHEDULE_PARAMS

    by_name = {p.name: p for p in RECORD_PARAMS}
    assert [p.flag for p in RECORD_PARAMS if p.cli] == [
        "--random-frames", "--neutral-ratio", "--interp-steps", "--hold-frames", "--seed", "--settle", "--sobol",
        "--png", "--jpeg-quality", "--neutral-jpeg-quality", "--interp-frames"]
    assert set(SCHEDULE_PARAMS) <= set(RECORD_PARAMS) and len(by_name) == len(RECORD_PARAMS)
    assert {n: p.default for n, p in by_name.items()} == {
        "random_frames": 500, "neutral_ratio": 0.75, "interp_steps": 4, "hold_frames": 7, "seed": 0,
        "settle": 0.25, "sampler": "uniform", "image_format": "jpg", "jpeg_quality": 75, "neutral_jpeg_quality": 40,
        "png_compression": 1, "interp_frames": "preview"}
    assert RecordSettings().values() == {n: p.default for n, p in by_name.items()}
    assert by_name["jpeg_quality"].vmin == 1 and by_name["jpeg_quality"].vmax == 100  # what a form's spin box needs
    assert by_name["image_format"].choices == ("jpg", "png")
    with pytest.raises(UserError, match="settle time must be >= 0 s, got -1"):
        RecordSettings(settle=-1).check()
    with pytest.raises(UserError, match="JPEG quality must be <= 100, got 101"):
        RecordSettings(jpeg_quality=101).check()

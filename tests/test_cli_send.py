"""``faceapp send`` end to end: the CLI opens the head's transport on a pseudo-terminal and the
bytes on the far side are checked; bad ports and values exit non-zero with one message."""
from __future__ import annotations

import json



from faceapp.cli import main


def frame(values: list[int]) -> bytes:
    """The alab-android head file's frame: FF FF, address 1, 14 bytes, sum8 over address+values."""
    body = bytes([1, *values])
    return b"\xff\xff" + body + bytes([sum(body) & 0xFF])


def test_send_values_to_alab_head(pty, capsys):
    values = [0, 128, 128, 10, 20, 30, 40, 50, 60, 70, 80, 128, 128, 255]
    rc = main(["send", "--head", "alab-android", "--port", pty.url, "--values", ",".join(map(str, values))])
    assert rc == 0
    assert pty.read(19, timeout=0.2) == frame(values)
    assert f"sent to alab-android via frame on {pty.url}" in capsys.readouterr().out


def test_send_pose_neutral(pty):
    assert main(["send", "--head", "alab-android", "--port", pty.url, "--pose", "neutral"]) == 0
    neutral = [0, 128, 128, 0, 0, 0, 0, 0, 0, 0, 0, 128, 128, 128]
    assert pty.read(19, timeout=0.2) == frame(neutral)


def test_send_clamps_and_says_so(pty, capsys):
    rc = main(["send", "--head", "alab-android", "--port", pty.url, "--values", "jaw_down=300,nod=-4",
               "--json"])
    assert rc == 0
    want = [0, 128, 128, 0, 0, 0, 0, 0, 0, 0, 255, 128, 0, 128]
    assert pty.read(19, timeout=0.2) == frame(want)
    out = json.loads(capsys.readouterr().out)
    assert out["values"]["jaw_down"] == 255 and out["values"]["nod"] == 0
    assert any("jaw_down: 300 clamped to 255" in n for n in out["clamped"])


def test_send_to_auflem_head_over_maestro(pty):
    rc = main(["send", "--head", "auflem-prototype", "--port", pty.url, "--values", "cheek_left=255"])
    assert rc == 0
    assert pty.read(20, timeout=0.2) == bytes.fromhex(
        "9f 08 00 40 25 20 38 30 22 30 3b 40 3e 20 1f 20 1f 20 1f")


def test_missing_port_exits_nonzero_with_message_and_no_traceback(capsys):
    rc = main(["send", "--head", "alab-android", "--port", "/dev/ttyNOPE", "--pose", "neutral"])
    assert rc != 0
    err = capsys.readouterr().err
    errors = [line for line in err.splitlines() if line.startswith("faceapp: error:")]
    assert len(errors) == 1 and "'/dev/ttyNOPE' does not exist" in errors[0]
    assert "Traceback" not in err


def test_busy_port_exits_nonzero(pty, capsys):
    from faceapp.hardware.transport import open_serial

    holder = open_serial(pty.url)
    try:
        rc = main(["send", "--head", "alab-android", "--port", pty.url, "--pose", "neutral"])
    finally:
        holder.close()
    assert rc != 0
    err = capsys.readouterr().err
    assert "busy" in err and "Traceback" not in err


def test_bad_values_write_nothing(pty, capsys):
    rc = main(["send", "--head", "alab-android", "--port", pty.url, "--values", "1,2,3"])
    assert rc != 0
    assert "has 14 actuators, got 3" in capsys.readouterr().err
    assert pty.read(1, timeout=0.05) == b""

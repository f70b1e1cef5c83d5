"""The live operator: the device model's force law, the evdev reader fed kernel-format records
through a FIFO, the scripted operator, and a live run that a scripted stick steers."""

from __future__ import annotations

import errno
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.config import from_dict
from common.coupling.base import INPUT, INPUT_LIVE, coupling_state, set_operator_input
from common.coupling.scenario import DesiredPath, HumanForceParams, PathParams, human_force
from common.runtime.sideloop import COLUMN, load_side_trace
from master import opinput
from master.opinput import EV_ABS, EV_REL, EV_SYN, EVENT, EvdevInput, ScriptInput, open_input
from master.process import operator_input

ROOT = Path(__file__).resolve().parents[1]
PATH = DesiredPath(PathParams(), (1.0, 1.2)).k


def _ev(kind: int, code: int, value: int) -> bytes:
    return EVENT.pack(0, 0, kind, code, value)


def _syn() -> bytes:
    return _ev(EV_SYN, 0, 0)


def test_the_device_model_pulls_toward_the_stick_and_falls_back_to_the_hand() -> None:
    dev = HumanForceParams(model="device", offset=(0.0, 0.0), amplitude=(0.0, 0.0), device_range=(0.3, 0.2)).k
    hand = HumanForceParams(model="spring-damper", offset=(0.0, 0.0), amplitude=(0.0, 0.0)).k
    x, dx = (1.1, 1.3), (0.1, -0.2)
    x0 = (1.0, 1.2)  # where the path starts
    f = human_force(dev, PATH, 2.0, x, dx, (1.0, -0.5), True)
    assert f == pytest.approx(
        (200.0 * (x0[0] + 0.3 - x[0]) - 10.0 * dx[0], 200.0 * (x0[1] - 0.1 - x[1]) - 10.0 * dx[1])
    )
    for t in (0.0, 2.0, 7.5):  # not live: exactly the spring-damper hand
        assert human_force(dev, PATH, t, x, dx, (1.0, -0.5), False) == human_force(hand, PATH, t, x, dx, (0, 0), False)


def test_the_input_slots_clip_and_a_bad_reading_is_not_live() -> None:
    w = coupling_state((0.0, 0.0))
    set_operator_input(w, (3.0, -0.25))
    assert list(w[INPUT : INPUT + 3]) == [1.0, -0.25, 1.0]
    set_operator_input(w, (float("nan"), 0.0))
    assert w[INPUT_LIVE] == 0.0
    set_operator_input(w, None)
    assert w[INPUT_LIVE] == 0.0


@pytest.fixture
def fifo(tmp_path: Path):
    p = tmp_path / "event0"
    os.mkfifo(p)
    dev = EvdevInput(p)  # a FIFO is no input device: the ioctl fails and the default range holds
    w = os.open(p, os.O_WRONLY | os.O_NONBLOCK)
    yield dev, w
    os.close(w)
    dev.close()


def test_stick_frames_apply_at_syn_report_and_partial_records_wait(fifo) -> None:
    dev, w = fifo
    assert dev.poll(0.0) is None
    os.write(w, _ev(EV_ABS, 0, 32767) + _ev(EV_ABS, 1, -32767))
    assert dev.poll(0.0) is None  # no SYN_REPORT yet: no frame
    os.write(w, _syn())
    assert dev.poll(0.0) == pytest.approx((1.0, 1.0))  # evdev's y grows downward: up is +
    frame = _ev(EV_ABS, 0, -16384) + _ev(EV_ABS, 1, 800) + _syn()
    os.write(w, frame[:30])
    assert dev.poll(0.0) == pytest.approx((1.0, 1.0))
    os.write(w, frame[30:])
    assert dev.poll(0.0) == pytest.approx((-0.5, 0.0), abs=1e-4)  # 800 is inside the dead zone


def test_a_mouse_is_integrated_and_held_at_full_scale(fifo) -> None:
    dev, w = fifo
    os.write(w, _ev(EV_REL, 0, 200) + _ev(EV_REL, 1, 100) + _syn())
    assert dev.poll(0.0) == pytest.approx((0.5, -0.25))
    os.write(w, _ev(EV_REL, 0, 4000) + _syn())
    assert dev.poll(0.0) == pytest.approx((1.0, -0.25))


def test_an_unplugged_device_reads_none_and_is_reopened(fifo, monkeypatch: pytest.MonkeyPatch) -> None:
    dev, w = fifo
    os.write(w, _ev(EV_ABS, 0, 32767) + _syn())
    assert dev.poll(0.0) is not None
    real = os.read

    def unplugged(fd: int, n: int) -> bytes:
        raise OSError(errno.ENODEV, "No such device")

    monkeypatch.setattr(opinput.os, "read", unplugged)
    assert dev.poll(1.0) is None and dev.fd is None
    monkeypatch.setattr(opinput.os, "read", real)
    assert dev.poll(1.5) is None  # not yet a second later
    dev.poll(2.0)
    assert dev.fd is not None  # reopened; the next frame is live again
    os.write(w, _ev(EV_ABS, 0, 0) + _syn())
    assert dev.poll(2.1) == (0.0, 0.0)


def test_a_script_is_interpolated_and_live_only_over_its_rows(tmp_path: Path) -> None:
    p = tmp_path / "op.csv"
    p.write_text("t,u_x,u_y\n1.0,0,0\n2.0,1,-0.5\n# hold\n4.0,1,-0.5\n")
    s = ScriptInput(p)
    assert s.poll(0.5) is None and s.poll(4.5) is None
    assert s.poll(1.5) == pytest.approx((0.5, -0.25)) and s.poll(3.0) == pytest.approx((1.0, -0.5))
    p.write_text("0,0,0\n1,0,x\n")
    with pytest.raises(ValueError, match=r"op\.csv:2: expected t,u_x,u_y numbers"):
        ScriptInput(p)
    p.write_text("1,0,0\n0.5,0,0\n")
    with pytest.raises(ValueError, match=r"op\.csv:2: times must be finite and sorted"):
        ScriptInput(p)


def test_bad_input_specs_are_explained() -> None:
    with pytest.raises(ValueError, match="expected auto, none, evdev:PATH or script:FILE"):
        open_input("gamepad")
    with pytest.raises(ValueError, match="No such file"):
        open_input("evdev:/nonexistent/event9")
    with pytest.raises(ValueError, match=r"needs coupling\.human\.model = 'device'"):
        operator_input("script:x.csv", "open-loop")
    assert operator_input(None, "open-loop") is None


@pytest.mark.live
def test_a_live_run_follows_a_stick_pushed_right(tmp_path: Path) -> None:
    # The operator pushes the stick fully right before the run starts and holds it: the hand pulls the
    # master toward x0 + 0.3 m against its own target stiffness, 200 / (200 + 100) of the way, and
    # the slave (position-force) follows the master.
    cfg = tmp_path / "device.toml"
    cfg.write_text('[path]\nkind = "hold"\n[coupling]\narchitecture = "position-force"\nenvironment = "viscous"\n'
                   '[coupling.human]\nmodel = "device"\noffset = [0.0, 0.0]\namplitude = [0.0, 0.0]\n')  # fmt: skip
    stick = tmp_path / "event0"
    os.mkfifo(stick)
    w = os.open(stick, os.O_RDWR)  # held open: the frame waits in the pipe for the master
    try:
        os.write(w, _ev(EV_ABS, 0, 32767) + _ev(EV_ABS, 1, 0) + _syn())
        out = tmp_path / "run"
        r = subprocess.run([sys.executable, "-m", "teleop", "run", "--duration", "8", "--config", str(cfg),
                            "--input", f"evdev:{stick}", "--rerun", "off", "--out", str(out)],
                           cwd=ROOT, capture_output=True, text=True, timeout=180)  # fmt: skip
    finally:
        os.close(w)
    assert r.returncode == 0, r.stderr[-3000:]
    master = json.loads((out / "master.json").read_text())
    assert any("operator input live (evdev" in e["text"] for e in master["events"])
    tr_m, tr_s = load_side_trace(out, "master"), load_side_trace(out, "slave")
    x0 = tr_m["refs"][0, :2]  # the held reference: where the path starts
    x = slice(COLUMN["x"], COLUMN["x"] + 2)
    xm, xs = tr_m["rows"][-500:, x].mean(0), tr_s["rows"][-500:, x].mean(0)
    assert xm - x0 == pytest.approx([0.2, 0.0], abs=0.02)
    assert xs == pytest.approx(xm, abs=0.02)


def test_offline_the_device_model_is_the_hand() -> None:
    from common.sim.lockstep import simulate

    hand = {"model": "spring-damper", "offset": [0.0, 0.0], "amplitude": [0.0, 0.0]}
    a = simulate(from_dict({"sim": {"duration": 1.0}, "coupling": {"human": hand}}), "pid", seed=1)
    b = simulate(from_dict({"sim": {"duration": 1.0}, "coupling": {"human": {**hand, "model": "device"}}}), "pid", 1)
    assert np.array_equal(a.master["x"], b.master["x"]) and np.array_equal(a.master["f_meas"], b.master["f_meas"])


def test_a_dropped_frame_is_skipped_to_the_next_report(fifo) -> None:
    dev, w = fifo
    os.write(w, _ev(EV_ABS, 0, 32767) + _syn())
    assert dev.poll(0.0) == pytest.approx((1.0, 0.0))
    os.write(w, _ev(EV_ABS, 0, -32767) + _ev(EV_SYN, opinput.SYN_DROPPED, 0) + _ev(EV_ABS, 1, 32767) + _syn())
    assert dev.poll(0.0) == pytest.approx((1.0, 0.0))  # the partial frame never applies
    os.write(w, _ev(EV_ABS, 1, 32767) + _syn())
    assert dev.poll(0.0) == pytest.approx((1.0, -1.0))


def test_auto_with_an_unreadable_device_falls_back_to_the_model(monkeypatch, capsys) -> None:
    monkeypatch.setattr(opinput, "find_device", lambda root=None: Path("/nonexistent/usb-pad-event-joystick"))
    assert open_input("auto") is None
    assert "cannot open /nonexistent/usb-pad-event-joystick" in capsys.readouterr().err


def test_a_hold_before_any_control_tick_computes_its_own_trig() -> None:
    from common.build import make_side
    from common.model.plant import plant_step

    cfg = from_dict({"master": {"q0": [0.0, 0.0], "dq0": [0.5, -0.3]}})
    side = make_side(cfg, "master", "pid", 0)
    y0 = side.y
    side.hold()  # a late first tick: the plant moves under zero torque
    assert side.y == plant_step(side.k.plant, 0.0, y0, (0.0, 0.0), cfg.sim.dt)

"""``--gui``: the engine's viewer, paced to the wall clock, or one line where there is no
display."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time

import pytest

from ddouble.cli import main
from ddouble.sim.viewer import ClockPacer


def test_without_a_display_gui_is_one_line_before_anything_starts(monkeypatch, capsys):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    if not sys.platform.startswith("linux"):
        pytest.skip("the display check is Linux's")
    for argv in (["walk", "--gui", "--duration", "0.1"], ["run", "--gui", "--duration", "0.1"]):
        assert main(argv) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "--gui needs a display" in err[0] and "--video" in err[0]


def test_gui_with_lockstep_is_refused_in_one_line(monkeypatch, capsys):
    from ddouble.sim import viewer

    monkeypatch.setenv("DISPLAY", ":0")  # (refused before any window would open)
    monkeypatch.setattr(viewer, "_x_display_opens", lambda: True)
    assert main(["run", "--gui", "--lockstep", "--duration", "0.1"]) == 2
    assert "--gui shows a networked run" in capsys.readouterr().err


def test_a_display_that_does_not_open_is_one_line(monkeypatch, capsys):
    import ctypes.util

    if not sys.platform.startswith("linux") or ctypes.util.find_library("X11") is None:
        pytest.skip("needs Linux with Xlib")
    monkeypatch.setenv("DISPLAY", ":4321")  # no X server there
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    assert main(["walk", "--gui", "--duration", "0.1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "cannot open the display ':4321'" in err[0]


def test_the_pacer_never_lets_simulated_time_run_ahead_of_the_clock():
    pacer = ClockPacer()
    t0 = time.monotonic()
    for k in range(6):
        pacer.wait(0.02 * k)
    assert time.monotonic() - t0 >= 0.1  # 0.1 s simulated took at least 0.1 s


def _start_xvfb() -> tuple[subprocess.Popen, str]:
    """An Xvfb on a free display, once it listens (its socket exists; a fixed sleep was too
    short on a loaded machine)."""
    from pathlib import Path

    for n in range(87, 97):
        sock = Path(f"/tmp/.X11-unix/X{n}")
        if sock.exists():
            continue
        xvfb = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "800x600x24"],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)  # fmt: skip
        deadline = time.monotonic() + 30.0
        while time.monotonic() < deadline and xvfb.poll() is None:
            if sock.exists():
                return xvfb, f":{n}"
            time.sleep(0.05)
        xvfb.kill()
        xvfb.wait(10)
    pytest.fail("Xvfb did not start on any of the displays :87-:96")


@pytest.mark.slow
@pytest.mark.skipif(shutil.which("Xvfb") is None, reason="needs Xvfb (a virtual display)")
def test_walk_gui_opens_the_window_and_keeps_json_clean(tmp_path):
    xvfb, display = _start_xvfb()
    try:
        env = {**os.environ, "DISPLAY": display}
        cmd = [sys.executable, "-m", "ddouble.cli", "walk", "--gui", "--duration", "0.3", "--json"]
        out = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=300)
    finally:
        xvfb.terminate()
        xvfb.wait(10)
    assert out.returncode == 0, out.stderr[-2000:]
    summary = json.loads(out.stdout)  # the GUI's chatter went to stderr
    assert summary["fell"] is False
    assert "Created GL" in out.stderr or "GL_VERSION" in out.stderr  # a window was opened

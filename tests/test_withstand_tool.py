"""tools/withstand.py: the oracle runs' velocity reflex and their bad input."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from ddouble.control.command_mux import MuxConfig
from ddouble.robot.types import Command

TOOL = Path(__file__).resolve().parents[1] / "tools" / "withstand.py"


def test_the_oracle_reflex_is_the_multiplexers_fed_the_ground_truth_at_every_tick(tool):
    reflex = tool("withstand").OracleReflex(velocity=True)
    walk = Command(vx_m_s=0.3, vy_m_s=-0.4)
    # The multiplexer's trigger: Ĉ at or above its threshold, held for its confirmation
    # (MuxConfig's defaults).
    threshold, confirm_s = MuxConfig().reflex_threshold, MuxConfig().reflex_confirm_s
    below = [0.0, threshold - 0.01, 0.0, 0.0]
    cmd, c_hat = reflex.step(1.0, walk, below)
    assert cmd == walk and c_hat.tolist() == below and reflex.fired_s is None
    t = 1.002
    while reflex.fired_s is None:
        cmd, _ = reflex.step(t, walk, np.array([0.0, threshold, 0.0, 0.0]))
        t += 0.002
        assert t < 1.1, "the reflex never fired"
    assert reflex.fired_s == pytest.approx(1.002 + confirm_s)
    # It reverses the motion (0.5 m/s along (0.6, -0.8)) at the speed it had (the default
    # gain, 1.0) ...
    assert MuxConfig().reflex_gain == 1.0
    assert (cmd.vx_m_s, cmd.vy_m_s) == pytest.approx((-0.3, 0.4))
    # ... for the reflex source's 1 s, then hands control back to the script.
    assert reflex.step(1.5, walk, [0.0] * 4)[0].vx_m_s == pytest.approx(-0.3)
    assert reflex.step(2.2, walk, [0.0] * 4)[0] == walk
    # Without the velocity reflex the command passes and the ground truth is still Ĉ.
    off = tool("withstand").OracleReflex(velocity=False)
    cmd, c_hat = off.step(1.0, walk, [0.0, 0.9, 0.0, 0.0])
    assert cmd == walk and c_hat[1] == 0.9 and off.fired_s is None
    # At the paper's 2.5 times the speed the sideways part is clamped to the 0.8 m/s limit.
    fast = tool("withstand").OracleReflex(velocity=True, reflex_gain=2.5)
    t = 1.0
    while fast.fired_s is None and t < 1.2:
        cmd, _ = fast.step(t, walk, np.array([0.0, 0.2, 0.0, 0.0]))
        t += 0.002
    assert (cmd.vx_m_s, cmd.vy_m_s) == pytest.approx((-0.75, 0.8))


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--oracle", "moon"], "unknown scenarios ['moon']"),
        (["--oracle", "flat", "--conditions", "full,fast"], "--conditions takes some of"),
        (["--oracle", "flat", "--seeds", "0"], "--seeds must be >= 1"),
        (["--oracle", "flat", "--mux", '{"reflex_gainx": 1}'], "--mux: "),
    ],
)
def test_bad_oracle_arguments_are_one_line_and_exit_2(tmp_path, args, message):
    res = subprocess.run(
        [sys.executable, str(TOOL), "--out", str(tmp_path / "o"), *args],
        capture_output=True,
        text=True,
        check=False,
    )
    assert res.returncode == 2
    assert message in res.stderr and "Traceback" not in res.stderr
    assert not (tmp_path / "o").exists()

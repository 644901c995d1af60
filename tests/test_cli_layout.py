"""The thin CLI: one module per command, one error path, ``--version``, ``python -m``;
configs that refuse bad fields by name and travel to child processes as JSON."""

from __future__ import annotations

import dataclasses
import subprocess
import sys

import pytest

from ddouble import __version__
from ddouble.cli import COMMANDS, CliError, build_parser, main
from ddouble.io.config import ConfigError, from_json, to_json
from ddouble.runs.perceive import PerceiveConfig
from ddouble.runs.session import SessionConfig


def test_ddouble_version_prints_the_package_version(capsys):
    with pytest.raises(SystemExit) as exc:
        build_parser().parse_args(["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out.strip() == f"ddouble {__version__}"


def test_python_dash_m_ddouble_shows_the_help_of_every_command():
    out = subprocess.run(
        [sys.executable, "-m", "ddouble", "--help"], capture_output=True, text=True, check=True
    ).stdout
    assert out.startswith("usage: ddouble")
    for command in COMMANDS:
        assert command.NAME in out


def test_every_command_module_has_add_parser_and_run():
    for command in COMMANDS:
        assert callable(command.add_parser) and callable(command.run), command.__name__


def test_a_cli_error_is_one_line_on_stderr_and_exit_2_without_a_traceback(monkeypatch, capsys):
    from ddouble.cli import scenarios

    def refuse(args):
        raise CliError("no scenarios today")

    monkeypatch.setattr(scenarios, "run", refuse)
    assert main(["scenarios"]) == 2
    captured = capsys.readouterr()
    assert captured.err == "ddouble scenarios: error: no scenarios today\n"
    assert "Traceback" not in captured.err and captured.out == ""


def test_a_cli_error_in_a_child_process_is_one_line_and_exit_2():
    proc = subprocess.run(
        [sys.executable, "-m", "ddouble.cli", "double", "--connect", "nowhere"],
        capture_output=True,
        text=True,
    )
    assert proc.returncode == 2
    lines = [x for x in proc.stderr.splitlines() if not x.startswith("pybullet build time")]
    assert len(lines) == 1 and lines[0].startswith("ddouble double: error: "), proc.stderr


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"duration_s": -1.0}, "duration_s"),
        ({"pair_every": 0}, "pair_every"),
        ({"grant_wait": "spin"}, "grant_wait"),
        ({"anchor_every_s": 0.0}, "anchor_every_s"),
        ({"snapshots_s": (1.0, float("nan"))}, "snapshots_s"),
        ({"overrides": ("duration_s",)}, "overrides"),
    ],
)
def test_a_session_config_refuses_a_bad_field_naming_it(kw, field):
    with pytest.raises(ConfigError, match=f"SessionConfig.{field} must be"):
        SessionConfig(scenario="flat", **kw)


def test_configs_are_frozen_and_keyword_only():
    cfg = SessionConfig(scenario="flat")
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.seed = 3  # type: ignore[misc]
    with pytest.raises(TypeError):
        SessionConfig("flat")  # type: ignore[misc]


def _component_configs():
    from ddouble.control.command_mux import MuxConfig
    from ddouble.control.contact import ContactConfig
    from ddouble.control.controller import ControllerConfig
    from ddouble.control.estimator import EstimatorConfig
    from ddouble.control.mpc import MPCConfig
    from ddouble.control.swing import SwingConfig
    from ddouble.control.wbc import WBCConfig
    from ddouble.hardware.a1_link import A1LinkConfig
    from ddouble.hardware.emulator import EmulatorConfig
    from ddouble.sim.simulated_a1 import SimConfig

    # (config, a field, a value it refuses)
    return [
        (SimConfig, "solver_iterations", 0),
        (ControllerConfig, "gait_period_s", 0.0),
        (WBCConfig, "torque_limit_nm", -1.0),
        (ContactConfig, "grace", 1.5),
        (MuxConfig, "reflex_threshold", float("nan")),
        (EstimatorConfig, "foot_noise", 0.0),
        (SwingConfig, "height_m", -0.1),
        (MPCConfig, "horizon", 0),
        (A1LinkConfig, "startup_max_joint_speed_rad_s", 0.0),
        (EmulatorConfig, "start_pose", "sitting"),
    ]


@pytest.mark.parametrize(("cls", "name", "bad"), _component_configs())
def test_component_configs_are_frozen_keyword_only_and_name_a_bad_field(cls, name, bad):
    cfg = cls()
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(cfg, name, getattr(cfg, name))
    with pytest.raises(TypeError):
        cls(getattr(cfg, dataclasses.fields(cls)[0].name))
    with pytest.raises(ConfigError, match=f"{cls.__name__}.{name} must be"):
        cls(**{name: bad})


def test_the_main_job_holds_its_session_and_must_be_synchronized():
    cfg = PerceiveConfig(session=SessionConfig(scenario="flat", seed=4))
    assert cfg.session.seed == 4 and cfg.threshold == 0.2
    with pytest.raises(ConfigError, match=r"PerceiveConfig.session.sync"):
        PerceiveConfig(session=SessionConfig(scenario="flat", sync=False))


def test_a_session_config_round_trips_through_json():
    cfg = SessionConfig(
        scenario="flat",
        overrides=("duration_s=3",),
        snapshots_s=(1.5, 2.0),
        real_options={"address": "127.0.0.1:8007", "confirm": False},
        anchor_every_s=0.5,
    )
    assert from_json(SessionConfig, to_json(cfg)) == cfg
    nested = PerceiveConfig(session=cfg, threshold=0.3)
    assert from_json(PerceiveConfig, to_json(nested)) == nested


def test_a_child_config_round_trips_through_its_json_file(tmp_path):
    from ddouble.runs.children import DoubleChild, RealSideChild, read_child, write_child

    real = RealSideChild(
        connect="127.0.0.1:7700",
        real="a1",
        real_options={"address": "127.0.0.1:8007", "confirm": False},
        overrides=("duration_s=3",),
        duration_s=2.5,
        loop_period_ms=2.5,
        reflex=False,
        snapshots_s=(1.5,),
        snapshot_dir=str(tmp_path),
    )
    assert read_child(write_child(real, tmp_path / "real.json")) == ("real-side", real)
    double = DoubleChild(connect="127.0.0.1:7700", anchor_every_s=0.5, grant_wait="block")
    assert read_child(write_child(double, tmp_path / "double.json")) == ("double", double)


def test_the_child_command_is_not_listed_and_refuses_a_bad_file(tmp_path, capsys):
    assert " child " not in build_parser().format_help()
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    assert main(["child", str(bad)]) == 2
    assert "not a child config file" in capsys.readouterr().err


def test_a_misspelled_name_gets_a_did_you_mean(capsys) -> None:
    from ddouble.cli import main

    assert main(["walk", "--scenario", "semi_f"]) == 2
    assert "(did you mean 'semi_fr'?)" in capsys.readouterr().err
    assert main(["run", "--real", "mujco"]) == 2
    assert "(did you mean 'mujoco'?)" in capsys.readouterr().err
    assert main(["train", "--model", "cnnn", "--data", "x", "--out", "y"]) == 2
    assert "(did you mean 'cnn'?)" in capsys.readouterr().err

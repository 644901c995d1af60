"""Scenario files, dotted-path overrides and their errors, through the API and the CLI."""

from __future__ import annotations

import json

import pytest

from ddouble import cli
from ddouble.runs.walk import WalkConfig
from ddouble.sim.scenario import (
    ScenarioError,
    apply_override,
    list_scenarios,
    load_scenario,
)
from ddouble.sim.terrain import Pit, SoftTile

SHIPPED = {
    "collapsible_fr",
    "flat",
    "incline7",
    "pitfall_grass",
    "pitfall_grass_shallow",
    "reflex_front",
    "reflex_side",
    "semi_fr",
    "soft_step6cm",
    "step6cm",
}


def test_every_shipped_scenario_loads():
    rows = list_scenarios()
    assert {n for n, _ in rows} >= SHIPPED
    for name, description in rows:
        s = load_scenario(name)
        assert s.name == name and s.description == description and description
        assert s.duration_s > 0
        assert [t for t, _ in s.commands] == sorted(t for t, _ in s.commands)
        assert len(s.element_names) == len(s.terrain.elements)


def test_command_script_is_held_until_the_next_set_point():
    s = load_scenario("semi_fr")
    assert s.command_at(0.0).vx_m_s == 0.0
    assert s.command_at(0.49).vx_m_s == 0.0
    assert s.command_at(0.5).vx_m_s == 0.5
    assert s.command_at(100.0).vx_m_s == 0.5


# -- overrides that work -----------------------------------------------------------------------
def test_override_tile_stiffness():
    base = load_scenario("semi_fr")
    s = load_scenario("semi_fr", ["terrain.tile.stiffness_n_m=3000"])
    (tile,) = s.terrain.elements
    assert isinstance(tile, SoftTile)
    assert tile.stiffness_n_m == 3000.0 and base.terrain.elements[0].stiffness_n_m == 4905.0
    # Nothing else changed.
    assert tile.damping_n_s_m == base.terrain.elements[0].damping_n_s_m
    assert s.source["terrain"]["elements"][0]["stiffness_n_m"] == 3000


def test_override_command_entry():
    s = load_scenario("semi_fr", ["commands.1.vx_m_s=1.0"])
    assert s.commands[1][1].vx_m_s == 1.0
    assert s.command_at(2.0).vx_m_s == 1.0
    assert s.command_at(0.0).vx_m_s == 0.0
    assert WalkConfig(scenario=s).vx_m_s == 1.0


def test_override_duration_and_several_at_once():
    s = load_scenario(
        "pitfall_grass",
        ["duration_s=3", "terrain.pit.depth_m=0.4", "terrain.pit.grass=false", "commands.0.t_s=0"],
    )
    assert s.duration_s == 3.0
    (pit,) = s.terrain.elements
    assert isinstance(pit, Pit) and pit.depth_m == 0.4 and pit.grass is False


def test_override_adds_a_cover_to_a_pit():
    s = load_scenario("pitfall_grass", ["terrain.pit.cover.stiffness_n_m=800"])
    (pit,) = s.terrain.elements
    assert isinstance(pit.cover, SoftTile) and pit.cover.stiffness_n_m == 800.0


def test_override_ground_friction_of_a_scenario_with_elements():
    s = load_scenario("semi_fr", ["terrain.ground_friction=0.7"])
    assert s.terrain.ground_friction == 0.7


def test_overrides_do_not_leak_into_the_next_load():
    load_scenario("semi_fr", ["terrain.tile.stiffness_n_m=3000"])
    assert load_scenario("semi_fr").terrain.elements[0].stiffness_n_m == 4905.0


# -- overrides and files that are refused ---------------------------------------------------------
@pytest.mark.parametrize(
    ("override", "named"),
    [
        ("terrain.tile.stifness_n_m=3000", "terrain.tile.stifness_n_m"),
        ("nonsense=1", "nonsense"),
        ("robot.start_yaw=1", "robot.start_yaw"),
        ("commands.1.speed=1", "commands.1.speed"),
        ("terrain.tile.stiffness_n_m.x=1", "terrain.tile.stiffness_n_m"),
        ("terrain.plank.stiffness_n_m=3000", "plank"),
        ("commands.7.vx_m_s=1", "commands.7"),
        ("terrain.tile.stiffness_n_m=soft", "terrain.tile.stiffness_n_m"),
        ("terrain.tile.stiffness_n_m=true", "terrain.tile.stiffness_n_m"),
        ("commands.1.vx_m_s=fast", "commands.1.vx_m_s"),
        ("duration_s=long", "duration_s"),
        ("duration_s=-1", "duration_s"),
        ("terrain.tile.stiffness_n_m=-3000", "terrain.tile.stiffness_n_m"),
        ("terrain.tile.stiffness_n_m=0", "terrain.tile.stiffness_n_m"),
        ("terrain.tile.damping_n_s_m=-1", "terrain.tile.damping_n_s_m"),
        ("terrain.tile.travel_limit_m=-0.1", "terrain.tile.travel_limit_m"),
        ("terrain.tile.stiffness_n_m=nan", "terrain.tile.stiffness_n_m"),
        ("terrain.tile.stiffness_n_m=inf", "terrain.tile.stiffness_n_m"),
        ("terrain.tile.center_xy_m=[1, 2, 3]", "terrain.tile.center_xy_m"),
        ("terrain.tile.flush=1", "terrain.tile.flush"),
        ("terrain.tile.surface_height_m=0.1", "terrain.tile"),
        ("terrain.tile.type=trampoline", "terrain.tile.type"),
        ("terrain.tile.stiffness_n_m", "terrain.tile.stiffness_n_m"),
    ],
)
def test_bad_override_raises_naming_the_key(override, named):
    with pytest.raises(ScenarioError) as info:
        load_scenario("semi_fr", [override])
    assert named in str(info.value)


def test_bad_incline_angle_is_refused():
    with pytest.raises(ScenarioError, match=r"terrain\.ramp\.angle_deg"):
        load_scenario("incline7", ["terrain.ramp.angle_deg=45"])


def test_scenario_error_is_a_value_error():
    assert issubclass(ScenarioError, ValueError)


def test_unknown_scenario_lists_the_shipped_ones():
    with pytest.raises(ScenarioError, match="unknown scenario 'no_such_place'") as info:
        load_scenario("no_such_place")
    assert "semi_fr" in str(info.value)


def test_malformed_toml_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text('name = "broken"\nduration_s = = 3\n[[commands]\n')
    with pytest.raises(ScenarioError, match="malformed TOML") as info:
        load_scenario(str(path))
    assert "broken.toml" in str(info.value)


def test_file_with_an_unknown_element_key(tmp_path):
    path = tmp_path / "typo.toml"
    path.write_text(
        'name = "typo"\n[[terrain.elements]]\ntype = "soft_tile"\nname = "mat"\n'
        "stifness_n_m = 3000.0\n"
    )
    with pytest.raises(ScenarioError, match=r"terrain\.mat\.stifness_n_m"):
        load_scenario(str(path))


def test_file_with_an_unknown_element_type_and_a_duplicate_name(tmp_path):
    path = tmp_path / "bad_type.toml"
    path.write_text('[[terrain.elements]]\ntype = "lava"\nname = "x"\n')
    with pytest.raises(ScenarioError, match=r"terrain\.x\.type"):
        load_scenario(str(path))
    path = tmp_path / "twice.toml"
    path.write_text('[[terrain.elements]]\ntype = "box"\nname = "b"\n' * 2)
    with pytest.raises(ScenarioError, match="'b' is used twice"):
        load_scenario(str(path))


def test_a_valid_file_by_path(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(
        'description = "mine"\nduration_s = 2.5\n[robot]\nstart_xy_m = [1.0, 2.0]\n'
        '[[terrain.elements]]\ntype = "box"\nname = "b"\nsize_m = [0.5, 0.5, 0.1]\n'
    )
    s = load_scenario(str(path), ["robot.start_yaw_rad=0.5", "terrain.b.size_m=[1, 1, 0.2]"])
    assert s.name == "mine" and s.duration_s == 2.5
    assert s.start_xy_m == (1.0, 2.0) and s.start_yaw_rad == 0.5
    assert s.terrain.elements[0].size_m == (1.0, 1.0, 0.2)


def test_apply_override_needs_key_equals_value():
    with pytest.raises(ScenarioError, match="key=value"):
        apply_override({}, "duration_s")


@pytest.mark.parametrize(
    ("name", "override"),
    [("semi_fr", "robot.start_yaw_rad=1.57"), ("flat", "terrain.ground_friction=0.8")],
)
def test_documented_override_of_a_default_value(name, override):
    s = load_scenario(name, [override])
    assert s.start_yaw_rad == 1.57 or s.terrain.ground_friction == 0.8


def test_override_element_by_index():
    s = load_scenario("semi_fr", ["terrain.elements.0.stiffness_n_m=3000"])
    assert s.terrain.elements[0].stiffness_n_m == 3000.0


# -- the CLI ---------------------------------------------------------------------------------
def test_cli_bad_set_exits_2_with_the_key_on_stderr(capsys):
    code = cli.main(["walk", "--scenario", "semi_fr", "--set", "terrain.tile.stiffness_n_m=-5"])
    err = capsys.readouterr().err
    assert code == 2
    assert "ddouble walk: error:" in err and "terrain.tile.stiffness_n_m" in err
    assert "Traceback" not in err


def test_cli_unknown_key_in_set_exits_2(capsys):
    code = cli.main(["walk", "--scenario", "semi_fr", "--set", "terrain.tile.bounciness=2"])
    err = capsys.readouterr().err
    assert code == 2 and "terrain.tile.bounciness" in err


def test_cli_unknown_scenario_exits_2(capsys):
    code = cli.main(["walk", "--scenario", "atlantis"])
    err = capsys.readouterr().err
    assert code == 2
    assert "unknown scenario 'atlantis'" in err and "semi_fr" in err


def test_cli_set_without_scenario_exits_2(capsys):
    code = cli.main(["walk", "--set", "duration_s=1"])
    assert code == 2 and "--set needs --scenario" in capsys.readouterr().err


def test_cli_bad_snapshot_times_exit_2(capsys):
    code = cli.main(["walk", "--scenario", "flat", "--snapshots", "0.5,soon"])
    assert code == 2 and "--snapshots" in capsys.readouterr().err


def test_cli_lists_scenarios(capsys):
    assert cli.main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name, description in list_scenarios():
        assert name in out and description in out
    assert cli.main(["scenarios", "--json"]) == 0
    rows = json.loads(capsys.readouterr().out)
    assert {r["name"] for r in rows} >= SHIPPED


def test_cli_demo_without_a_model_says_how_to_get_one(monkeypatch, tmp_path, capsys):
    monkeypatch.setenv("DDOUBLE_MODEL", str(tmp_path / "absent.safetensors"))
    assert cli.main(["demo", "--json"]) == 2
    err = capsys.readouterr().err
    assert "absent.safetensors" in err and "make model" in err


def test_cli_demo_reaches_the_main_job_on_the_demo_scenario(monkeypatch, tmp_path):
    import ddouble.perception.checkpoint as train
    import ddouble.runs.perceive as perceive

    class Reached(Exception):
        pass

    seen = {}

    def fake_run(cfg, on_progress=None, listeners=()):
        seen["cfg"] = cfg
        raise Reached

    model = tmp_path / "m.safetensors"
    model.write_bytes(b"x")
    monkeypatch.setenv("DDOUBLE_MODEL", str(model))
    monkeypatch.setattr(train, "load_model", lambda path: None)
    monkeypatch.setattr(perceive, "run_perceive", fake_run)
    with pytest.raises(Reached):
        cli.main(["demo", "--json"])
    assert seen["cfg"].session.scenario == "demo" and seen["cfg"].session.reflex


def test_scenarios_show_lists_keys_that_set_accepts(capsys) -> None:
    import json as _json

    from ddouble.cli import main
    from ddouble.sim.scenario import list_scenarios, load_scenario, settable_keys

    for name, _ in list_scenarios():
        for key, value in settable_keys(name).items():
            load_scenario(name, [f"{key}={_json.dumps(value)}"])  # every shown key is settable
    assert main(["scenarios", "show", "semi_fr"]) == 0
    out = capsys.readouterr().out
    assert "stiffness_n_m = 4905.0" in out and "terrain.tile.stiffness_n_m" in out
    assert main(["scenarios", "show"]) == 2

"""``ddouble scenarios``: list the shipped scenarios, or show one (its TOML and --set keys)."""

from __future__ import annotations

import argparse
import json

from ddouble.cli._common import CliError, load_scenario_or_error

NAME = "scenarios"


def add_parser(sub) -> argparse.ArgumentParser:
    scen = sub.add_parser(
        NAME,
        help="list the shipped scenarios; `scenarios show NAME`: its TOML and --set keys",
    )
    scen.add_argument("action", nargs="?", choices=["show"], help="show one scenario")
    scen.add_argument("name", nargs="?", help="with show: the scenario (name or TOML path)")
    scen.add_argument("--json", action="store_true", help="print as JSON")
    return scen


def run(args: argparse.Namespace) -> int:
    from ddouble.sim.scenario import ScenarioError, list_scenarios, scenario_path, settable_keys

    if args.action == "show":
        if not args.name:
            raise CliError("scenarios show needs a NAME (`ddouble scenarios` lists them)")
        load_scenario_or_error(args.name, [])  # a file that does not load is no scenario
        try:
            path, keys = scenario_path(args.name), settable_keys(args.name)
        except ScenarioError as exc:
            raise CliError(exc) from None
        if args.json:
            print(json.dumps({"path": str(path), "settable": keys}, indent=2))
            return 0
        print(f"# {path}")
        print(path.read_text().rstrip())
        print("\n# settable with --set KEY=VALUE (current values):")
        width = max((len(k) for k in keys), default=0)
        for key, value in keys.items():
            print(f"#   {key:<{width}}  {json.dumps(value)}")
        return 0
    rows = list_scenarios()
    if args.json:
        print(json.dumps([{"name": n, "description": d} for n, d in rows], indent=2))
        return 0
    width = max(len(n) for n, _ in rows)
    for name, desc in rows:
        print(f"{name:<{width}}  {desc}")
    print("\n(`ddouble scenarios show NAME`: its TOML and the keys --set can change)")
    return 0

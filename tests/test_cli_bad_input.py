"""Every command, given input a person might mistype, exits 2 with one clear line on stderr
that names the bad thing (the flag, the value or the path), without a traceback, and before
it runs for long, starts a process or talks to a robot.

The commands run in this process (``ddouble.cli.main``); the bad files (garbage bytes,
truncated or wrong-typed JSON/TOML, corrupt checkpoints and datasets) are made once.
"""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ddouble.cli import main
from ddouble.data.datasets import FORMAT_VERSION, sha256_file
from ddouble.perception.checkpoint import checkpoint_paths
from ddouble.perception.online import default_model_path
from perception_fakes import make_dataset

#: A synchronizer address where nothing listens (a case that got as far as connecting
#: would fail there at once, and not with the message the case expects).
NOWHERE = "127.0.0.1:1"

# (argv, a text the error line must contain); {d} is the folder of bad files, {model} the
# shipped checkpoint.
CASES = [
    # --- the command itself ---
    ("nosuch", "invalid choice: 'nosuch'"),
    # --- walk ---
    ("walk --duration -1", "argument --duration: expected a positive number, got '-1'"),
    ("walk --vx nan", "argument --vx: expected a finite number, got 'nan'"),
    ("walk --vx fast", "argument --vx: expected a number, got 'fast'"),
    ("walk --seed x", "argument --seed: invalid int value: 'x'"),
    ("walk --scenario nosuch", "unknown scenario 'nosuch'"),
    ("walk --scenario {d}/missing.toml", "scenario file {d}/missing.toml not found"),
    ("walk --scenario {d}/emptydir.toml", "scenario file {d}/emptydir.toml is a directory"),
    ("walk --scenario {d}/truncated.toml", "{d}/truncated.toml: malformed TOML"),
    ("walk --scenario {d}/wrongtype.toml", "{d}/wrongtype.toml: duration_s must be a number"),
    ("walk --scenario {d}/wrongterrain.toml", "{d}/wrongterrain.toml: terrain must be a table"),
    ("walk --scenario {d}/binary.toml", "{d}/binary.toml: not a TOML scenario file"),
    ("walk --scenario flat --set nosuch.key=1", "unknown key 'nosuch' in override 'nosuch.key=1'"),
    ("walk --scenario flat --set duration_s=abc", "duration_s must be a number, got 'abc'"),
    ("walk --scenario flat --set duration_s=-1", "duration_s must be > 0"),
    ("walk --scenario flat --set duration_s", "override 'duration_s' must look like key=value"),
    ("walk --set duration_s=3", "--set needs --scenario NAME"),
    ("walk --scenario flat --snapshots 1,x", "--snapshots takes comma-separated seconds"),
    ("walk --scenario flat --snapshots 1,nan", "--snapshots times must be finite"),
    ("walk --out {d}/garbage.parquet", "argument --out: {d}/garbage.parquet is a file"),
    ("walk --out {d}/garbage.parquet/run", "under {d}/garbage.parquet, a file"),
    # --- scenarios ---
    ("scenarios list", "argument action: invalid choice: 'list'"),
    ("scenarios show", "scenarios show needs a NAME"),
    ("scenarios show nosuch", "unknown scenario 'nosuch'"),
    ("scenarios show {d}/truncated.toml", "{d}/truncated.toml: malformed TOML"),
    ("scenarios show {d}/wrongtype.toml", "{d}/wrongtype.toml: duration_s must be a number"),
    ("scenarios show {d}/wrongterrain.toml", "{d}/wrongterrain.toml: terrain must be a table"),
    ("scenarios show {d}/binary.toml", "{d}/binary.toml: not a TOML scenario file"),
    # --- bench ---
    ("bench nosuch", "argument what: invalid choice: 'nosuch'"),
    ("bench controller --duration -1", "argument --duration: expected a positive number"),
    ("bench controller --rt-priority 5", "--rt-priority needs --paced"),
    ("bench controller --duration 0.5", "duration_s must be longer than the 1 s the statistics"),
    ("bench perception --model {d}/missing.safetensors", "{d}/missing.safetensors"),
    ("bench perception --model {d}/ck_garbage", "{d}/ck_garbage/model.safetensors: corrupt"),
    ("bench qp --out {d}/garbage.parquet", "argument --out: {d}/garbage.parquet is a file"),
    # --- sync-server ---
    ("sync-server --port 70000", "port must be a TCP port (0-65535), got 70000"),
    ("sync-server --port -1", "port must be a TCP port (0-65535), got -1"),
    ("sync-server --port abc", "argument --port: invalid int value: 'abc'"),
    ("sync-server --pair-every 0", "pair_every must be an integer ≥ 1, got 0"),
    ("sync-server --event-loop nosuch", "argument --event-loop: invalid choice: 'nosuch'"),
    ("sync-server --token secret", "--token on the command line is readable by every user"),
    ("sync-server --token-file {d}/missing.token", "cannot read the token file {d}/missing.token"),
    ("sync-server --token-file {d}/empty.token", "token file {d}/empty.token is empty"),
    ("sync-server --token-file {d}/shared.token", "{d}/shared.token is accessible by others"),
    ("sync-server --host 0.0.0.0", "binding to '0.0.0.0'"),
    # --- double ---
    ("double", "the following arguments are required: --connect"),
    ("double --connect nohost", "expected HOST:PORT (e.g. 127.0.0.1:7700), got 'nohost'"),
    ("double --connect 127.0.0.1:70000", "expected HOST:PORT (e.g. 127.0.0.1:7700), got '127.0"),
    ("double --connect 127.0.0.1:-1", "expected HOST:PORT (e.g. 127.0.0.1:7700), got '127.0"),
    ("double --connect {nowhere} --anchor-every 0", "argument --anchor-every: expected a posit"),
    ("double --connect {nowhere} --grant-wait spin", "argument --grant-wait: invalid choice"),
    ("double --connect {nowhere} --scenario nosuch", "unknown scenario 'nosuch'"),
    ("double --connect {nowhere} --set nosuch=1", "unknown key nosuch"),
    ("double --connect {nowhere} --snapshots 1,nan", "--snapshots times must be finite"),
    ("double --connect {nowhere} --token-file {d}/missing.token", "{d}/missing.token"),
    # --- real-side ---
    ("real-side --connect 127.0.0.1:70000", "expected HOST:PORT (e.g. 127.0.0.1:7700), got"),
    ("real-side --connect {nowhere} --rt-priority 0", "--rt-priority takes a priority from 1"),
    (
        "real-side --connect {nowhere} --real replay:{d}/x.parquet --rt-priority 5",
        "--rt-priority is for a live real side, not --real replay",
    ),
    ("real-side --connect {nowhere} --real nosuch", "unknown real side 'nosuch'"),
    ("real-side --connect {nowhere} --real replay:", "--real replay needs an argument"),
    ("real-side --connect {nowhere} --real replay:{d}/missing.parquet", "{d}/missing.parquet"),
    (
        "real-side --connect {nowhere} --real replay:{d}/garbage.parquet",
        "{d}/garbage.parquet is not a readable Parquet log",
    ),
    ("real-side --connect {nowhere} --real a1", "backend a1 needs an address: --a1-address"),
    (
        "real-side --connect {nowhere} --real a1 --a1-address 10.0.0.1:8007",
        "10.0.0.1 is not a loopback address: commanding the real A1 needs an explicit "
        "confirmation (--a1-confirm)",
    ),
    (
        "real-side --connect {nowhere} --real a1 --a1-address 127.0.0.1:70000",
        "--a1-address: expected an A1 address HOST:PORT",
    ),
    ("real-side --connect {nowhere} --a1-confirm", "--a1-confirm is an option of --real a1"),
    ("real-side --connect {nowhere} --duration -1", "argument --duration: expected a positive"),
    ("real-side --connect {nowhere} --loop-period-ms 0", "argument --loop-period-ms: expected"),
    ("real-side --connect {nowhere} --perception-timeout-ms nan", "--perception-timeout-ms"),
    ("real-side --connect {nowhere} --scenario {d}/truncated.toml", "malformed TOML"),
    ("real-side --connect {nowhere} --set nosuch=1", "unknown key nosuch"),
    ("real-side --connect {nowhere} --snapshots 1,x", "--snapshots takes comma-separated"),
    # --- estimator ---
    ("estimator --connect 127.0.0.1:70000", "expected HOST:PORT (e.g. 127.0.0.1:7700), got"),
    ("estimator --connect {nowhere} --model {d}/missing.safetensors", "{d}/missing.safetensors"),
    ("estimator --connect {nowhere} --model {d}/emptydir", "{d}/emptydir/model.safetensors"),
    ("estimator --connect {nowhere} --model {d}/ck_garbage", "corrupt weights file"),
    ("estimator --connect {nowhere} --model {d}/ck_truncated", "corrupt model card (not JSON"),
    ("estimator --connect {nowhere} --model {d}/ck_wrongtype", "a window spec must be an obj"),
    ("estimator --connect {nowhere} --model {d}/ck_list", "not a ddouble model card"),
    ("estimator --connect {nowhere} --pair-every 0", "pair_every must be an integer ≥ 1"),
    ("estimator --connect {nowhere} --pair-every x", "argument --pair-every: invalid int"),
    # --- teleop (refused before the terminal or the network) ---
    ("teleop --connect nohost:70000", "expected HOST:PORT (e.g. 127.0.0.1:7700), got 'nohost"),
    ("teleop --connect {nowhere} --max-vx -1", "argument --max-vx: expected a positive number"),
    ("teleop --connect {nowhere} --max-vy nan", "argument --max-vy: expected a finite number"),
    ("teleop --connect {nowhere} --token-file {d}/missing.token", "{d}/missing.token"),
    # --- run ---
    ("run --real nosuch", "unknown real side 'nosuch'"),
    ("run --real sim:x", "--real sim takes no argument (got 'sim:x')"),
    ("run --scenario nosuch", "unknown scenario 'nosuch'"),
    ("run --scenario {d}/binary.toml", "{d}/binary.toml: not a TOML scenario file"),
    ("run --set nosuch=1", "unknown key nosuch"),
    ("run --duration -1", "argument --duration: expected a positive number, got '-1'"),
    ("run --real-loop-ms 0", "argument --real-loop-ms: expected a positive number, got '0'"),
    ("run --live 70000", "argument --live: expected a TCP port (0-65535), got '70000'"),
    ("run --grant-wait spin", "argument --grant-wait: invalid choice: 'spin'"),
    ("run --anchor-every -1", "argument --anchor-every: expected a positive number"),
    ("run --out {d}/garbage.parquet", "argument --out: {d}/garbage.parquet is a file"),
    ("run --model {d}/missing.safetensors", "{d}/missing.safetensors"),
    ("run --model {d}/ck_truncated", "{d}/ck_truncated/model.json: corrupt model card"),
    ("run --lockstep --model default", "--model runs over the synchronizer (no --lockstep"),
    ("run --no-sync --model default", "--model runs over the synchronizer (no --lockstep"),
    ("run --lockstep --live", "--live streams a networked run (no --lockstep)"),
    ("run --lockstep --real replay:{d}/run.parquet", "--real replay runs networked only"),
    ("run --real replay:{d}/missing.parquet", "--real replay: log not found: {d}/missing.parquet"),
    ("run --real replay:{d}/garbage.parquet", "{d}/garbage.parquet is not a readable Parquet"),
    ("run --real replay:{d}/gooddata/trials/syn_rigid_0.parquet", "is not a `ddouble run` log"),
    ("run --real a1", "backend a1 needs an address: --a1-address HOST:PORT"),
    ("run --real a1 --a1-address 10.0.0.1:8007", "10.0.0.1 is not a loopback address"),
    ("run --real a1 --a1-address 127.0.0.1:70000", "--a1-address: expected an A1 address"),
    ("run --a1-address 127.0.0.1:8007", "--a1-address is an option of --real a1, not of --re"),
    # --- assess-sync, assess-anchor ---
    ("assess-sync --duration -1", "argument --duration: expected a positive number"),
    ("assess-sync --real-loop-ms nan", "argument --real-loop-ms: expected a finite number"),
    ("assess-sync --out {d}/garbage.parquet", "argument --out: {d}/garbage.parquet is a file"),
    ("assess-anchor --every 0", "argument --every: expected a positive number, got '0'"),
    ("assess-anchor --step-at -1", "argument --step-at: expected a positive number"),
    ("assess-anchor --flat-duration nan", "argument --flat-duration: expected a finite"),
    # --- collect ---
    ("collect", "the following arguments are required: --out"),
    ("collect --protocol nosuch --out {d}/c", "argument --protocol: invalid choice: 'nosuch'"),
    ("collect --out {d}/c --trials 0", "trials must be None or an integer ≥ 1, got 0"),
    ("collect --out {d}/c --workers -1", "workers must be an integer ≥ 0"),
    ("collect --protocol paper --real mujoco --out {d}/c", "mujoco real side is held out"),
    ("collect --protocol benchmark --randomize-dynamics --out {d}/c", "no --randomize-dynamic"),
    ("collect --out {d}/garbage.parquet", "argument --out: {d}/garbage.parquet is a file"),
    ("collect --out {d}/truncated_manifest", "{d}/truncated_manifest/manifest.json is not val"),
    ("collect --out {d}/list_manifest", "{d}/list_manifest/manifest.json is not a dataset ma"),
    # --- train ---
    ("train --data {d}/missingdata --out {d}/m", "{d}/missingdata is not a dataset"),
    ("train --data {d}/truncated_manifest --out {d}/m", "manifest.json is corrupt (not JSON"),
    ("train --data {d}/list_manifest --out {d}/m", "manifest.json is not a dataset manifest"),
    ("train --data {d}/text_trials --out {d}/m", "'trials' must be a list of trial entries"),
    ("train --data {d}/no_file --out {d}/m", "trial entry 0 has no 'trial_id'"),
    ("train --data {d}/garbledata --out {d}/m --epochs 1", "is not readable Parquet"),
    ("train --data {d}/gooddata {d}/gooddata --out {d}/m", "a dataset is given twice"),
    ("train --model cnnn --data {d}/gooddata --out {d}/m", "unknown model 'cnnn'"),
    ("train --data {d}/gooddata --out {d}/m --epochs 0", "epochs, batch size and threads must"),
    ("train --data {d}/gooddata --out {d}/m --val-fraction nan", "val_fraction must be in"),
    ("train --data {d}/gooddata --out {d}/m --lr -1", "argument --lr: expected a positive"),
    ("train --data {d}/gooddata --out {d}/m --loss nosuch", "argument --loss: invalid choice"),
    ("train --data {d}/gooddata --out {d}/garbage.parquet", "argument --out: {d}/garbage.par"),
    # --- evaluate ---
    ("evaluate --model {d}/missing.safetensors --data {d}/gooddata --out {d}/e", "missing.saf"),
    ("evaluate --model {d}/ck_garbage --data {d}/gooddata --out {d}/e", "corrupt weights file"),
    ("evaluate --model {d}/ck_wrongtype --data {d}/gooddata --out {d}/e", "a window spec"),
    ("evaluate --model {model} --data {d}/missingdata --out {d}/e", "{d}/missingdata is not a"),
    ("evaluate --model {model} --data {d}/list_manifest --out {d}/e", "not a dataset manifest"),
    (
        "evaluate --model {model} --data {d}/garbledata --out {d}/e --split all --no-figures",
        "trial file trials/syn_collapsible_0.parquet is not readable Parquet",
    ),
    (
        "evaluate --model {model} --data {d}/wrongcolumns --out {d}/e --split all --no-figures",
        "lacks columns ['time_s'",
    ),
    ("evaluate --model {model} --data {d}/gooddata --out {d}/e --split x", "argument --split"),
    ("evaluate --model {model} --data {d}/gooddata --out {d}/e --timing-repeats -1", "timing_"),
    (
        "evaluate --model {model} --data {d}/gooddata --out {d}/e --split-from {d}/missing.json",
        "{d}/missing.json",
    ),
    ("evaluate --model {model} --data {d}/gooddata --out {d}/garbage.parquet", "--out: {d}/g"),
    # --- benchmark ---
    ("benchmark nosuch", "argument what: invalid choice: 'nosuch'"),
    (
        "benchmark perception --model {d}/missing.safetensors --data {d}/b --out {d}/bo",
        "{d}/missing.safetensors",
    ),
    ("benchmark perception --model {d}/ck_garbage --data {d}/b --out {d}/bo", "corrupt weight"),
    ("benchmark perception --engines nosuch --data {d}/b --out {d}/bo", "engines ['nosuch']"),
    (
        "benchmark perception --model {model} --score-only --data {d}/missingdata --out {d}/bo",
        "{d}/missingdata/pybullet is not a dataset",
    ),
    ("benchmark perception --out {d}/garbage.parquet", "argument --out: {d}/garbage.parquet"),
    # --- a1-emulator ---
    ("a1-emulator --port 70000", "port must be a port number 1–65535 or 0"),
    ("a1-emulator --port -1", "port must be a port number 1–65535 or 0"),
    ("a1-emulator --start-pose sitting", "argument --start-pose: invalid choice: 'sitting'"),
    ("a1-emulator --duration 0", "argument --duration: expected a positive number, got '0'"),
    ("a1-emulator --scenario nosuch", "unknown scenario 'nosuch'"),
    ("a1-emulator --set nosuch=1", "unknown key nosuch"),
    # --- experiments ---
    ("experiments --out {d}/x --only nosuch", "unknown experiments ['nosuch']"),
    ("experiments --out {d}/x --real nosuch", "--real takes sim and/or mujoco"),
    ("experiments --out {d}/x --repeats 0", "--repeats must be ≥ 1"),
    ("experiments --out {d}/x --reflex-gain -1", "--reflex-gain: expected a positive number"),
    ("run --scenario flat --reflex-gain 0", "--reflex-gain: expected a positive number"),
    ("experiments --out {d}/x --model {d}/missing.safetensors", "{d}/missing.safetensors"),
    ("experiments --out {d}/x --model {d}/ck_garbage", "corrupt weights file"),
    ("experiments --out {d}/garbage.parquet", "argument --out: {d}/garbage.parquet is a file"),
    # --- demo ---
    ("demo --real nosuch", "--real takes sim or mujoco, got 'nosuch'"),
    ("demo --real a1", "--real takes sim or mujoco, got 'a1'"),
    ("demo --real replay:{d}/run.parquet", "--real takes sim or mujoco, got 'replay:"),
    ("demo --model {d}/missing.safetensors", "{d}/missing.safetensors"),
    ("demo --model {d}/ck_garbage", "corrupt weights file"),
    ("demo --duration -1", "argument --duration: expected a positive number, got '-1'"),
    ("demo --live 70000", "argument --live: expected a TCP port (0-65535), got '70000'"),
    ("demo --seed x", "argument --seed: invalid int value: 'x'"),
    ("demo --out {d}/garbage.parquet", "argument --out: {d}/garbage.parquet is a file"),
    # --- export ---
    ("export", "--mcap"),
    ("export --mcap {d}/missingrun", "log not found: {d}/missingrun"),
    ("export --mcap {d}/emptydir", "log not found: {d}/emptydir/log.parquet"),
    ("export --mcap {d}/garbage.parquet", "{d}/garbage.parquet is not a readable Parquet log"),
    ("export --mcap {d}/killed", "{d}/killed/log.partial.arrows is not a readable partial log"),
    ("export --mcap {d}/gooddata/trials/syn_rigid_0.parquet", "missing columns ['step'"),
    # --- child (a session's own, internal) ---
    ("child {d}/missing.json", "{d}/missing.json: not a child config file"),
    ("child {d}/truncated.json", "{d}/truncated.json: not a child config file"),
    ("child {d}/child_unknown.json", "unknown command 'nosuch'"),
    ("child {d}/child_wrongtype.json", "DoubleChild.connect must be text, got 5"),
    ("child {d}/child_missing_field.json", "DoubleChild.connect is missing"),
    ("child {d}/child_list_config.json", "DoubleChild must be an object"),
]


def _copy_checkpoint(dest: Path) -> Path:
    weights, card, _ = checkpoint_paths(default_model_path())
    dest.mkdir()
    shutil.copy(weights, dest / "model.safetensors")
    shutil.copy(card, dest / "model.json")
    return dest


@pytest.fixture(scope="module")
def bad(tmp_path_factory) -> Path:
    """The folder of bad inputs (and of one good synthetic dataset to misuse)."""
    d = tmp_path_factory.mktemp("bad")
    (d / "garbage.parquet").write_bytes(b"PAR1\x00\x01 these are not the bytes of a table")
    (d / "truncated.toml").write_text('[terrain\nname = "x')
    (d / "wrongtype.toml").write_text('name = "w"\ndescription = "w"\nduration_s = "long"\n')
    (d / "wrongterrain.toml").write_text('name = "w"\ndescription = "w"\nterrain = 5\n')
    (d / "binary.toml").write_bytes(b"\xff\xfe\x00 not text")
    (d / "truncated.json").write_text('{"command": "double", "config": {')
    for name, token, mode in (("empty", "", 0o600), ("shared", "abc", 0o644)):
        (d / f"{name}.token").write_text(token)
        (d / f"{name}.token").chmod(mode)
    (d / "emptydir").mkdir()
    (d / "emptydir.toml").mkdir()
    (d / "killed").mkdir()
    (d / "killed" / "log.partial.arrows").write_bytes(b"not an arrow stream, not at all")
    # Checkpoints: garbage weights, a truncated card, a card whose window is not a table,
    # a card that is a JSON list.
    text = checkpoint_paths(default_model_path())[1].read_text()
    (_copy_checkpoint(d / "ck_garbage") / "model.safetensors").write_bytes(b"garbage")
    (_copy_checkpoint(d / "ck_truncated") / "model.json").write_text(text[: len(text) // 2])
    card = json.loads(text)
    card["window"] = "wide"
    (_copy_checkpoint(d / "ck_wrongtype") / "model.json").write_text(json.dumps(card))
    (_copy_checkpoint(d / "ck_list") / "model.json").write_text("[]")
    # Datasets: a good one, one whose trial is garbage (with a matching checksum), and
    # manifests that are truncated, a list, with trials as text, with an entry lacking keys.
    good = make_dataset(d / "gooddata", n_per_kind=2, rows=100)
    garbled = d / "garbledata"
    shutil.copytree(good, garbled)
    manifest = json.loads((garbled / "manifest.json").read_text())
    (garbled / manifest["trials"][0]["file"]).write_bytes(b"PAR1 garbage")
    manifest["trials"][0]["sha256"] = sha256_file(garbled / manifest["trials"][0]["file"])
    (garbled / "manifest.json").write_text(json.dumps(manifest))
    # A trial that is a readable table of the wrong columns (with a matching checksum).
    wrong = d / "wrongcolumns"
    shutil.copytree(good, wrong)
    manifest = json.loads((wrong / "manifest.json").read_text())
    pq.write_table(pa.table({"x": [1.0, 2.0]}), wrong / manifest["trials"][0]["file"])
    manifest["trials"][0]["sha256"] = sha256_file(wrong / manifest["trials"][0]["file"])
    (wrong / "manifest.json").write_text(json.dumps(manifest))
    manifests = {
        "truncated_manifest": '{"trials": [',
        "list_manifest": "[1, 2]",
        "text_trials": json.dumps({"format_version": FORMAT_VERSION, "trials": "x"}),
        "no_file": json.dumps({"format_version": FORMAT_VERSION, "trials": [{"status": "ok"}]}),
    }
    for name, content in manifests.items():
        (d / name).mkdir()
        (d / name / "manifest.json").write_text(content)
    # A session's child configs: an unknown command, a wrong type, a missing field, a list.
    children = {
        "child_unknown": {"command": "nosuch", "config": {}},
        "child_wrongtype": {"command": "double", "config": {"connect": 5}},
        "child_missing_field": {"command": "double", "config": {"scenario": "flat"}},
        "child_list_config": {"command": "double", "config": ["127.0.0.1:1"]},
    }
    for name, content in children.items():
        (d / f"{name}.json").write_text(json.dumps(content))
    return d


def _argv(template: str, d: Path) -> list[str]:
    return template.format(d=d, model=default_model_path(), nowhere=NOWHERE).split()


def _message_lines(err: str) -> list[str]:
    """stderr without argparse's usage block (``usage:`` and its indented continuation)
    and without pybullet's build-time banner."""
    lines, in_usage = [], False
    for line in err.splitlines():
        if line.startswith("usage:"):
            in_usage = True
            continue
        if in_usage and line.startswith(" "):
            continue
        in_usage = False
        if line.strip() and not line.startswith("pybullet build time"):
            lines.append(line)
    return lines


@pytest.mark.parametrize(("argv", "expected"), CASES, ids=[argv for argv, _ in CASES])
def test_a_bad_input_gets_one_clear_line_naming_it_and_no_traceback(
    argv: str, expected: str, bad: Path, tmp_path, monkeypatch, capsys
) -> None:
    # No session token: nothing here may authenticate to anything; outputs land in tmp_path.
    monkeypatch.delenv("DDOUBLE_TOKEN", raising=False)
    monkeypatch.delenv("DDOUBLE_TOKEN_FILE", raising=False)
    monkeypatch.chdir(tmp_path)
    try:
        code = main(_argv(argv, bad))
    except SystemExit as exc:  # argparse's own errors
        code = exc.code
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err, err
    lines = _message_lines(err)
    assert len(lines) == 1, err
    command = argv.split()[0]
    prefix = "ddouble" if command == "nosuch" else f"ddouble {command}"
    assert lines[0].startswith(prefix) and ": error: " in lines[0], err
    assert expected.format(d=bad) in lines[0], err


def test_a_sync_server_on_a_port_in_use_says_so_in_one_line(capsys) -> None:
    import socket

    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen()
        port = taken.getsockname()[1]
        assert main(["sync-server", "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"127.0.0.1:{port} is in use" in err and "--port 0" in err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1

"""The synchronizer-related commands reject bad input with exit code 2 and a clear message."""

from __future__ import annotations

import pytest

from ddouble.cli import build_parser, main


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (
            ["run", "--real", "bogus"],
            "ddouble run: error: unknown real side 'bogus' "
            "(choose from: sim, mujoco, a1, replay:PATH)",
        ),
        (["run", "--scenario", "nonexistent"], "ddouble run: error: unknown scenario 'nonexist"),
        (["run", "--set", "nope"], "ddouble run: error: override 'nope' must look like key="),
        (["double", "--connect", "nonsense"], "ddouble double: error: expected HOST:PORT"),
        (["double", "--connect", "h:99999"], "ddouble double: error: expected HOST:PORT"),
        (["double", "--connect", "127.0.0.1:7700", "--scenario", "nonexistent"], "unknown scen"),
        (["real-side", "--connect", "nonsense"], "ddouble real-side: error: expected HOST:PORT"),
        (
            ["real-side", "--connect", "127.0.0.1:7700", "--real", "a1"],
            "needs an address: --a1-address",
        ),
        (["sync-server", "--host", "0.0.0.0"], "ddouble sync-server: error: binding to '0.0.0.0'"),
        (["sync-server", "--pair-every", "0"], "pair_every must be"),
    ],
)
def test_bad_input_exits_2_with_a_clear_message(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str], monkeypatch
) -> None:
    # No session token in the environment: binding off loopback must be refused, not served.
    monkeypatch.delenv("DDOUBLE_TOKEN", raising=False)
    monkeypatch.delenv("DDOUBLE_TOKEN_FILE", raising=False)
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert message in err, err
    assert "Traceback" not in err


def test_double_without_a_synchronizer(capsys: pytest.CaptureFixture[str]) -> None:
    # Port 1 on loopback: nothing listens there.
    assert main(["double", "--connect", "127.0.0.1:1"]) == 2
    err = capsys.readouterr().err
    assert "ddouble double: error: cannot reach the synchronizer at 127.0.0.1:1" in err


def test_a_double_that_fails_leaves_the_ctrl_c_handler_as_it_was() -> None:
    import signal

    before = signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)
    assert main(["double", "--connect", "127.0.0.1:1"]) == 2
    assert (signal.getsignal(signal.SIGINT), signal.getsignal(signal.SIGTERM)) == before


def test_argparse_errors_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["double"])  # --connect is required
    assert exc.value.code == 2
    assert "--connect" in capsys.readouterr().err


def test_bench_accepts_sync() -> None:
    assert build_parser().parse_args(["bench", "sync"]).what == "sync"


@pytest.mark.parametrize("command", ["demo", "run", "assess-sync"])
def test_real_loop_period_option(command: str) -> None:
    extra = ["--scenario", "flat"] if command == "run" else []
    parser = build_parser()
    default = parser.parse_args([command, *extra]).real_loop_ms
    assert default == (2.5 if command == "assess-sync" else None)  # None: nominal 2 ms
    assert parser.parse_args([command, *extra, "--real-loop-ms", "2.2"]).real_loop_ms == 2.2
    with pytest.raises(SystemExit):
        parser.parse_args([command, *extra, "--real-loop-ms", "-1"])


def test_grant_wait_and_anchor_options() -> None:
    parser = build_parser()
    # The split-deployment double polls; a run on one machine blocks (see grant_wait).
    assert parser.parse_args(["double", "--connect", "h:1"]).grant_wait == "poll"
    assert parser.parse_args(["run"]).grant_wait == "block"
    assert parser.parse_args(["run", "--grant-wait", "poll"]).grant_wait == "poll"
    assert parser.parse_args(["run"]).anchor_every is None
    assert parser.parse_args(["run", "--anchor-every", "0.5"]).anchor_every == 0.5
    for bad in (
        ["run", "--grant-wait", "spin"],
        ["double", "--connect", "h:1", "--anchor-every", "0"],
    ):
        with pytest.raises(SystemExit):
            parser.parse_args(bad)


@pytest.mark.slow
def test_lockstep_run_with_re_anchoring_reports_its_moves(capsys) -> None:
    import json

    argv = ["run", "--lockstep", "--scenario", "flat", "--duration", "1.6", "--json"]
    summaries = []
    for extra in ([], ["--anchor-every", "0.5"]):
        assert main([*argv, *extra]) == 0
        out = capsys.readouterr().out
        summaries.append(json.loads(out[out.index("{") :]))
    free, held = summaries
    assert "anchors" not in free
    assert held["anchors"] == 3 and held["anchor_put_off"] == 0
    assert held["true_xy_gap_end_m"] < 0.6 * free["true_xy_gap_end_m"]


def test_a_missing_replay_log_is_refused_before_any_process_starts(tmp_path, capsys) -> None:
    assert main(["run", "--real", f"replay:{tmp_path / 'none.parquet'}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"ddouble run: error: --real replay: log not found: {tmp_path / 'none.parquet'}"]


@pytest.mark.slow
def test_a_child_that_fails_is_reported_in_its_own_line_without_a_traceback(
    tmp_path, capsys
) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    from ddouble.double.replay import NEEDED

    # A log with every column a replay reads passes the check before the processes start;
    # its steps are text, so the real side fails once it is running.
    bad_steps = tmp_path / "bad_steps.parquet"
    pq.write_table(
        pa.table({c: ["a", "b"] if c == "step" else [0.0, 0.1] for c in NEEDED}), bad_steps
    )
    assert main(["run", "--real", f"replay:{bad_steps}", "--duration", "1"]) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    # The real side's own reason comes first (the double's lost link is a consequence).
    assert "ddouble run: error: ddouble real-side: error:" in err and "'a'" in err

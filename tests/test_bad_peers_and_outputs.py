"""A peer that is not a synchronizer, and outputs that must not be lost or half-written."""

from __future__ import annotations

import math
import socket
import threading
import time
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from ddouble.cli import main
from ddouble.perception.online import default_model_path
from ddouble.runs.walk import MAX_WALK_S, WalkConfig
from ddouble.sync import protocol as P
from ddouble.sync.client import ObserverLink, RealLink


@pytest.fixture(autouse=True)
def _no_session_token(monkeypatch):
    """Nothing here authenticates; a developer's token settings must not change the cases."""
    monkeypatch.delenv("DDOUBLE_TOKEN", raising=False)
    monkeypatch.delenv("DDOUBLE_TOKEN_FILE", raising=False)


class _HttpPeer:
    """A TCP server on localhost that answers every connection with ``replies`` (an HTTP
    error page by default), 0.2 s apart."""

    def __init__(
        self, *replies: bytes, default=b"HTTP/1.0 400 Bad Request\r\nContent-Length: 0\r\n\r\n"
    ):
        self.replies = replies or (default,)
        self.sock = socket.create_server(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self._stop = False
        self._thread = threading.Thread(target=self._serve, daemon=True)
        self._thread.start()

    def _serve(self) -> None:
        self.sock.settimeout(0.1)
        while not self._stop:
            try:
                conn, _ = self.sock.accept()
            except TimeoutError:
                continue
            except OSError:
                return
            with conn:
                for reply in self.replies:
                    conn.sendall(reply)
                    time.sleep(0.2)
                time.sleep(0.5)

    def close(self) -> None:
        self._stop = True
        self._thread.join(2)
        self.sock.close()


@pytest.fixture
def http_peer():
    peer = _HttpPeer()
    yield peer
    peer.close()


def test_an_observer_told_garbage_by_its_peer_gets_a_connection_error_naming_the_peer(http_peer):
    link = ObserverLink("127.0.0.1", http_peer.port)
    said = f"the peer at 127.0.0.1:{http_peer.port} does not speak the ddouble sync protocol"
    try:
        with pytest.raises(ConnectionError, match=said):
            deadline = time.monotonic() + 5
            while time.monotonic() < deadline:
                link.recv(0.2)
        with pytest.raises(ConnectionError, match=said):  # and stays broken
            link.recv(0.2)
    finally:
        link.close()


def test_a_real_side_link_told_garbage_is_lost_at_once_with_the_reason(http_peer):
    link = RealLink("127.0.0.1", http_peer.port, ())
    try:
        # (a timeout would return False: the raise is the loss ending the wait)
        with pytest.raises(ConnectionError, match="does not speak the ddouble sync protocol"):
            link.wait_start(timeout_s=5.0)
        assert not link.alive and f"127.0.0.1:{http_peer.port}" in link.error
    finally:
        link.close()


def test_a_malformed_frame_after_the_start_loses_the_real_sides_link_and_says_so():
    peer = _HttpPeer(P.encode(P.Start(0)), b"\xff" * 16)
    link = RealLink("127.0.0.1", peer.port, ())
    try:
        assert link.wait_start(timeout_s=5.0)  # the START came
        deadline = time.monotonic() + 5.0
        while link.alive and time.monotonic() < deadline:
            time.sleep(0.01)
        assert not link.alive
        assert link.error.startswith(f"the synchronizer at 127.0.0.1:{peer.port} sent a malformed")
    finally:
        link.close()
        peer.close()


def test_the_estimator_pointed_at_something_else_says_so_in_one_line(http_peer, capsys):
    code = main(["estimator", "--connect", f"127.0.0.1:{http_peer.port}"])
    err = capsys.readouterr().err
    assert code == 1, err  # the estimator's exit for a lost link
    assert "Traceback" not in err
    lines = [ln for ln in err.splitlines() if ln.strip() and not ln.startswith("pybullet")]
    assert len(lines) == 1 and "does not speak the ddouble sync protocol" in lines[0], err


def test_an_ensemble_is_not_written_over_one_of_its_members(tmp_path, capsys):
    for suffix in (".safetensors", ".json"):
        shipped = default_model_path().with_suffix(suffix)
        (tmp_path / f"member{suffix}").write_bytes(shipped.read_bytes())
    model = str(tmp_path / "member.safetensors")
    before = Path(model).read_bytes()
    code = main(["ensemble", "--member", model, "--member", model, "--out", model])
    err = capsys.readouterr().err
    assert code == 2 and "is the member" in err, err
    assert Path(model).read_bytes() == before


def _walk_log_with_a_nan_time(path: Path) -> Path:
    """A ``ddouble walk`` log of half a second whose 5th row's time is NaN."""
    code = main(["walk", "--scenario", "flat", "--duration", "0.5", "--out", str(path)])
    assert code == 0
    log = path / "log.parquet"
    table = pq.read_table(log)
    times = table.column("time_s").to_pylist()
    times[4] = math.nan
    table = table.set_column(table.column_names.index("time_s"), "time_s", pa.array(times))
    pq.write_table(table, log)
    return path


@pytest.mark.parametrize("flag", ["--mcap", "--ros2-mcap"])
def test_an_export_that_fails_leaves_the_old_file_and_no_partial_one(flag, tmp_path, capsys):
    pytest.importorskip("foxglove" if flag == "--mcap" else "mcap_ros2")
    run = _walk_log_with_a_nan_time(tmp_path / "walk")
    out = tmp_path / "out.mcap"
    out.write_bytes(b"an earlier export")
    capsys.readouterr()
    code = main(["export", flag, str(run), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2, err
    assert "Traceback" not in err and "row 4" in err, err
    assert out.read_bytes() == b"an earlier export"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.mcap", "walk"]


def test_a_walk_longer_than_an_hour_is_refused_before_anything_is_allocated():
    with pytest.raises(ValueError, match=r"duration_s must be in \(0, 3600\] s"):
        WalkConfig(duration_s=MAX_WALK_S + 1, use_scenario_duration=False)
    WalkConfig(duration_s=MAX_WALK_S, use_scenario_duration=False)  # the bound itself is fine


def test_a_bad_token_file_in_the_environment_is_one_line_before_anything_connects(
    tmp_path, monkeypatch, capsys
):
    monkeypatch.setenv("DDOUBLE_TOKEN_FILE", str(tmp_path / "missing.token"))
    for command in ("estimator", "ros2-bridge"):
        code = main([command, "--connect", "127.0.0.1:1"])
        err = capsys.readouterr().err
        assert code == 2 and "Traceback" not in err, err
        assert "missing.token" in err and len(err.strip().splitlines()) == 1, err

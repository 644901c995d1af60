"""The online estimator (same numbers as offline, gaps, bad samples, over the synchronizer),
the reflex on the real side, and the main job's figures."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
import torch

from ddouble.control.command_mux import MuxConfig
from ddouble.double.discrepancy import STATE_NAMES
from ddouble.double.runtime import RealSideConfig, run_real_side
from ddouble.double.sides import SideSpec
from ddouble.io.table_log import TableLog
from ddouble.perception.estimator import Estimator
from ddouble.perception.models import build_model
from ddouble.perception.online import OnlineEstimator, run_estimator
from ddouble.perception.windows import Normalizer, Trial, WindowSpec
from ddouble.robot import a1_constants as a1
from ddouble.runs.perceive import perception_summary
from ddouble.sim.scenario import load_scenario
from ddouble.sync import protocol as P
from ddouble.sync.server import ServerConfig
from sync_fakes import RawPeer, ServerThread, started_session, wait_until


def make_estimator(name: str, spec: WindowSpec, seed: int = 0) -> Estimator:
    """An untrained (random-weight) model: enough to compare online with offline."""
    torch.manual_seed(seed)
    model = build_model(name, spec.n_channels, spec.length, spec.n_outputs)
    rng = np.random.default_rng(seed)
    norm = Normalizer(rng.normal(0, 0.1, spec.n_channels), rng.uniform(0.5, 2, spec.n_channels))
    return Estimator(name, model, spec, norm)


def make_trial(n: int = 80, seed: int = 1) -> Trial:
    rng = np.random.default_rng(seed)
    return Trial(
        trial_id="t",
        kind="semi",
        lead="FR",
        family="tile",
        time_s=np.arange(n) / 50.0,
        disc=rng.normal(0, 0.05, (n, len(STATE_NAMES))),
        c_gt=np.zeros((n, 4)),
        contact=rng.integers(0, 2, (n, 4)).astype(float),
        real_force=rng.uniform(0, 80, (n, 4)),
    )


@pytest.mark.parametrize(
    ("name", "spec"),
    [("cnn", WindowSpec()), ("tcn", WindowSpec(layout="robot", extras=("contact",)))],
)
def test_online_estimates_equal_the_offline_ones_sample_by_sample(name, spec):
    est = make_estimator(name, spec)
    trial = make_trial()
    offline = est.estimate_trial(trial)  # (T, 4), NaN before first_index
    online = OnlineEstimator(est)
    got = []
    for i in range(len(trial)):
        c = online.push(trial.disc[i], trial.contact[i], trial.real_force[i])
        got.append(np.full(4, np.nan) if c is None else c)
    got = np.array(got)
    assert np.isnan(got[: spec.first_index]).all()
    np.testing.assert_allclose(got[spec.first_index :], offline[spec.first_index :], atol=1e-6)
    assert ((got[spec.first_index :] >= 0) & (got[spec.first_index :] <= 1)).all()


@pytest.mark.parametrize("streaming", [True, False])
def test_a_calibrated_model_online_equals_offline_and_ignores_a_static_offset(streaming):
    spec = WindowSpec(calibration_s=(0.2, 0.5))
    est = make_estimator("cnn", spec)
    trial = make_trial()
    offline = est.estimate_trial(trial)
    online = OnlineEstimator(est, streaming=streaming)
    got = []
    for i in range(len(trial)):
        c = online.push(
            trial.disc[i], trial.contact[i], trial.real_force[i], time_s=trial.time_s[i]
        )
        got.append(np.full(4, np.nan) if c is None else c)
    got = np.array(got)
    assert np.isnan(got[: spec.first_index]).all()  # no estimate later than without it
    np.testing.assert_allclose(got[spec.first_index :], offline[spec.first_index :], atol=1e-6)
    np.testing.assert_allclose(online.offset, trial.disc[10:25].mean(axis=0))
    # A constant offset of the whole stream (another robot's static error) changes nothing;
    # without the calibration it does.
    shifted = Trial(**{**trial.__dict__, "disc": trial.disc + 0.3})
    np.testing.assert_allclose(est.estimate_trial(shifted), offline, atol=1e-6, equal_nan=True)
    plain = make_estimator("cnn", WindowSpec())
    assert not np.allclose(
        plain.estimate_trial(shifted)[25:], plain.estimate_trial(trial)[25:], atol=1e-3
    )


def test_a_calibration_span_must_end_by_the_first_window_and_a_trial_must_cover_it():
    from ddouble.perception.windows import WindowError, features

    with pytest.raises(WindowError, match="calibration_s"):
        WindowSpec(calibration_s=(0.2, 0.8))  # the first window ends at 0.5 s
    spec = WindowSpec(calibration_s=(0.2, 0.5))
    assert WindowSpec.from_dict(spec.to_dict()) == spec
    assert "calibration_s" not in WindowSpec().to_dict()  # old cards read as before
    late = make_trial()
    late.time_s = late.time_s + 1.0
    with pytest.raises(WindowError, match="no sample in the calibration span"):
        features(late, spec)


def test_a_stream_joined_after_the_span_calibrates_on_its_first_samples(caplog):
    est = make_estimator("cnn", WindowSpec(calibration_s=(0.2, 0.5)))
    trial = make_trial()
    online = OnlineEstimator(est)
    outs = [
        online.push(trial.disc[i], trial.contact[i], trial.real_force[i], time_s=3.0 + i / 50)
        for i in range(40)
    ]
    assert "after the calibration span" in caplog.text
    np.testing.assert_allclose(online.offset, trial.disc[:15].mean(axis=0))
    assert all(o is None for o in outs[:25]) and outs[25] is not None


def test_a_gap_or_a_non_finite_sample_restarts_the_window():
    est = make_estimator("cnn", WindowSpec())
    trial = make_trial()
    online = OnlineEstimator(est)
    for i in range(30):
        online.push(trial.disc[i], trial.contact[i], trial.real_force[i])
    assert online.push(trial.disc[30], trial.contact[30], trial.real_force[30]) is not None
    # After a gap, no estimate until a full window of new samples has arrived.
    assert online.push(trial.disc[31], trial.contact[31], trial.real_force[31], True) is None
    outs = [
        online.push(trial.disc[i], trial.contact[i], trial.real_force[i]) for i in range(32, 57)
    ]
    assert all(o is None for o in outs[:-1]) and outs[-1] is not None
    # The estimate after the gap uses only samples after it: same as a fresh estimator.
    fresh = OnlineEstimator(est)
    for i in range(31, 57):
        last = fresh.push(trial.disc[i], trial.contact[i], trial.real_force[i])
    np.testing.assert_allclose(outs[-1], last, atol=1e-7)
    bad = trial.disc[57].copy()
    bad[4] = np.nan
    assert online.push(bad, trial.contact[57], trial.real_force[57]) is None
    assert online.push(trial.disc[58], trial.contact[58], trial.real_force[58]) is None
    assert online.resets == 2


def _pair(step: int, rng) -> P.Pair:
    def st(vec):
        return P.State(step, step * 0.002, 0.0, 0.002, 0.001, vec, np.array([1, 0, 0, 1], bool))

    real = rng.normal(0, 0.1, P.STATE_DIM)
    return P.Pair(st(real), st(real - rng.normal(0, 0.05, P.STATE_DIM)))


def test_estimator_observer_sends_estimates_to_the_real_side():
    est = make_estimator("cnn", WindowSpec())
    srv = ServerThread(ServerConfig(pair_every=10))
    box: dict = {}
    th = threading.Thread(
        target=lambda: box.setdefault("stats", run_estimator("127.0.0.1", srv.port, est)),
        daemon=True,
    )
    th.start()
    try:
        wait_until(lambda: len(srv.server.observers) == 1, 20.0, "the estimator")
        real, double = started_session(srv)
        rng = np.random.default_rng(0)
        pairs = [_pair(10 * k, rng) for k in range(40)]
        for p in pairs:
            double.send(P.Ready(p.step))
            real.send(p.real)
            double.expect(P.Grant, where=lambda m, n=p.step: m.step >= n)
            double.send(p.double)
        while real.recv(1.0) is not None:  # until the estimates stop coming
            pass
        got = [m for m in real.received if isinstance(m, P.Estimate)]
    finally:
        srv.stop()
        th.join(5)
    # One estimate per pair once the window is full (first index 25), for the right steps,
    # equal to the offline computation on the same pairs.
    assert [e.step for e in got] == [p.step for p in pairs[25:]]
    ref = OnlineEstimator(est)
    expected = [ref.push_pair(p) for p in pairs]
    for e, x in zip(got, expected[25:], strict=True):
        np.testing.assert_allclose(e.c_hat, x, atol=1e-6)
        assert np.isfinite(e.latency_s)
    assert box["stats"].estimates == len(got)


@pytest.mark.slow
def test_the_real_side_reflex_reverses_the_motion_on_a_high_estimate():
    """An observer says FR is collapsing: the real side's executed command (forwarded to the
    double and the observers) becomes the reflex's, opposite to the motion."""
    srv = ServerThread()
    double = RawPeer(srv.port, P.Role.DOUBLE)
    obs = RawPeer(srv.port, P.Role.ESTIMATOR)
    wait_until(lambda: len(srv.server.observers) == 1)
    spec = SideSpec(
        scenario=load_scenario("semi_fr"), backend="sim", imperfect=False
    )  # forward 0.5 m/s from 0.5 s
    box: dict = {}
    th = threading.Thread(
        target=lambda: box.setdefault(
            "figures",
            run_real_side(
                # (2 s: room for a loaded machine between the estimates and the end)
                RealSideConfig(spec=spec, host="127.0.0.1", port=srv.port, duration_s=2.0)
            ),
        ),
        daemon=True,
    )
    th.start()
    try:
        double.expect(P.Start, 20.0)
        forward = obs.expect(P.CommandMsg, 10.0, where=lambda m: m.vx_m_s > 0)
        assert forward.source == P.CommandSource.SCRIPT
        # Estimates every 50 ms until the reflex comes: it waits for MuxConfig's confirmation
        # of them (by the real side's clock; a loaded machine may read two at once).
        reflex, k = None, 0
        while reflex is None and k < 200:
            obs.send(P.Estimate(forward.step + 25 * k, np.array([0.0, 0.6, 0.0, 0.0]), 0.01))
            k += 1
            try:
                reflex = obs.expect(
                    P.CommandMsg, 0.05, where=lambda m: m.source == P.CommandSource.REFLEX
                )
            except AssertionError:  # not yet
                pass
        assert reflex is not None, "no reflex after 200 estimates"
        th.join(20)
        while double.recv(0.3) is not None:
            pass
    finally:
        srv.stop()
    assert reflex.vx_m_s == pytest.approx(-MuxConfig().reflex_gain * 0.5)
    assert reflex.step > forward.step
    figures = box["figures"]
    assert figures["estimates_received"] == k >= 2
    assert len(figures["reflexes"]) == 1 and figures["reflexes"][0]["c_hat"][1] == 0.6
    # The double was sent the same executed command.
    sent = [m for m in double.received if isinstance(m, P.CommandMsg)]
    assert any(m.source == P.CommandSource.REFLEX and m.vx_m_s < 0 for m in sent)


@pytest.mark.slow
def test_no_reflex_records_estimates_but_keeps_the_command():
    srv = ServerThread()
    double = RawPeer(srv.port, P.Role.DOUBLE)  # kept open: START needs a double
    obs = RawPeer(srv.port, P.Role.ESTIMATOR)
    wait_until(lambda: len(srv.server.observers) == 1)
    spec = SideSpec(scenario=load_scenario("semi_fr"), backend="sim", imperfect=False)
    cfg = RealSideConfig(spec=spec, host="127.0.0.1", port=srv.port, duration_s=1.0, reflex=False)
    box: dict = {}
    th = threading.Thread(target=lambda: box.setdefault("f", run_real_side(cfg)), daemon=True)
    th.start()
    try:
        forward = obs.expect(P.CommandMsg, 20.0, where=lambda m: m.vx_m_s > 0)
        obs.send(P.Estimate(forward.step, np.array([0.9, 0.9, 0.9, 0.9]), 0.01))
        th.join(20)
        while obs.recv(0.3) is not None:
            pass
        cmds = [m for m in obs.received if isinstance(m, P.CommandMsg)]
        double.close()
    finally:
        srv.stop()
    assert box["f"]["estimates_received"] == 1 and box["f"]["reflexes"] == []
    assert all(c.source != P.CommandSource.REFLEX for c in cmds)


# -- figures of the main job --------------------------------------------------------------------
def synthetic_log(delay_rows: int, false_alarm_at: int | None = None) -> TableLog:
    """50 Hz rows: FR's C_gt ramps from 0 to 0.6 from row 100; Ĉ follows ``delay_rows`` late."""
    log = TableLog()
    n = 200
    gt = np.clip((np.arange(n) - 100) / 20.0, 0, 0.6)
    hat = np.concatenate([np.zeros(delay_rows), gt[: n - delay_rows]])
    if false_alarm_at is not None:
        hat[false_alarm_at] = 0.5
    for i in range(n):
        row = {"step": 10 * i, "double_step": 10 * i, "time_s": i / 50.0, "gap_before": False}
        row["real_wall_s"] = row["double_wall_s"] = i / 50.0
        for side in ("real", "double"):
            row[f"{side}_compute_ms"] = 1.0
        for name in ("real_q_FR_upper_rad", "double_q_FR_upper_rad"):
            row[name] = np.sin(i / 5)
        for name in ("real_dq_FR_upper_rad_s", "double_dq_FR_upper_rad_s"):
            row[name] = np.cos(i / 5)
        row["disc_yaw_rad"] = 0.0
        for leg in a1.LEGS:
            row[f"real_c_gt_{leg}"] = float(gt[i]) if leg == "FR" else 0.0
            row[f"c_hat_{leg}"] = float(hat[i]) if leg == "FR" else 0.0
            row[f"real_k_gt_{leg}_n_m"] = 10000.0
        row["cmd_source"] = 0
        log.append(row)
    return log


def test_summary_detection_latency_mae_and_false_alarms():
    s = perception_summary(synthetic_log(delay_rows=5), None)
    # C_gt reaches 0.2 at row 104; Ĉ (5 rows late) at row 109: 0.1 s.
    assert s["collapse_onset_s"] == pytest.approx(104 / 50)
    assert s["detection_latency_s"] == pytest.approx(5 / 50)
    assert s["detected"] and s["false_alarms"] == 0
    assert s["mae_percent_FL"] == 0.0
    gt = np.clip((np.arange(200) - 100) / 20.0, 0, 0.6)
    hat = np.concatenate([np.zeros(5), gt[:195]])
    assert s["mae_percent_FR"] == pytest.approx(100 * np.mean(np.abs(hat - gt)))
    s2 = perception_summary(synthetic_log(delay_rows=0, false_alarm_at=20), None)
    assert s2["false_alarms"] == 1 and s2["alarms"] == 2
    assert s2["first_alarm_s"] == pytest.approx(20 / 50)
    assert s2["detection_latency_s"] == 0.0
    assert s2["early_alarm"] is False  # crossed upward exactly at the onset: 0 s, a detection


def test_summary_counts_an_estimate_already_high_at_onset_as_an_early_alarm():
    # Ĉ is at 0.5 on the row before the onset (104) and at 0.2 on it: already high.
    s = perception_summary(synthetic_log(delay_rows=0, false_alarm_at=103), None)
    assert s["early_alarm"] is True
    assert s["detected"] is False and s["detection_latency_s"] is None


@pytest.mark.slow
def test_the_real_side_stops_and_stands_when_the_estimator_goes_quiet():
    """The estimator speaks until ~0.8 s, then dies: the real side's watchdog stops the robot
    (SAFE, zero velocity, forwarded to the double) ~100 ms later and says so in its figures."""

    srv = ServerThread()
    double = RawPeer(srv.port, P.Role.DOUBLE)
    obs = RawPeer(srv.port, P.Role.ESTIMATOR)
    wait_until(lambda: len(srv.server.observers) == 1)
    spec = SideSpec(scenario=load_scenario("semi_fr"), backend="sim", imperfect=False)
    box: dict = {}
    cfg = RealSideConfig(
        spec=spec, host="127.0.0.1", port=srv.port, duration_s=1.4, expect_estimates=True
    )
    th = threading.Thread(target=lambda: box.setdefault("figures", run_real_side(cfg)), daemon=True)
    th.start()
    try:
        double.expect(P.Start, 20.0)
        t0 = time.monotonic()
        while (elapsed := time.monotonic() - t0) < 0.8:  # estimates ~20 ms behind
            step = max(int((elapsed - 0.02) * 500), 0)
            obs.send(P.Estimate(step, np.zeros(4), 0.02))
            time.sleep(0.02)
        safe = obs.expect(P.CommandMsg, 10.0, where=lambda m: m.source == P.CommandSource.SAFE)
        th.join(20)
        while double.recv(0.3) is not None:
            pass
    finally:
        srv.stop()
    assert (safe.vx_m_s, safe.vy_m_s, safe.yaw_rate_rad_s) == (0.0, 0.0, 0.0)
    figures = box["figures"]
    assert 0.8 < figures["perception_lost_s"] < 1.2
    assert "estimate" in figures["safe_stop_reason"]
    assert figures["safe_s"] > 0.15
    sent = [m for m in double.received if isinstance(m, P.CommandMsg)]
    assert sent[-1].source == P.CommandSource.SAFE  # latched to the end


@pytest.mark.slow
def test_a_stopped_real_side_counts_the_steps_it_executed(monkeypatch):
    from ddouble.double import runtime

    sleeps = []  # the loop waits once per step, after asking whether to stop
    sleep_until = runtime.sleep_until
    monkeypatch.setattr(runtime, "sleep_until", lambda t: (sleeps.append(t), sleep_until(t)))

    class StopAfter:
        def __init__(self, k: int) -> None:
            self.k = k

        @property
        def requested(self) -> bool:
            return len(sleeps) >= self.k  # asked before step k: steps 0..k-1 ran

    srv = ServerThread()
    double = RawPeer(srv.port, P.Role.DOUBLE)  # kept open: START needs a double
    spec = SideSpec(scenario=load_scenario("flat"), backend="sim", imperfect=False)
    cfg = RealSideConfig(spec=spec, host="127.0.0.1", port=srv.port, duration_s=1.0)
    try:
        figures = runtime._run_real_side(cfg, StopAfter(120))
        double.close()
    finally:
        srv.stop()
    assert figures["steps"] == 120

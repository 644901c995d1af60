"""The main job end to end: synchronizer, double, simulated real robot and the online
estimator with the shipped model, as separate processes; its run folder and report."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from ddouble import cli
from ddouble.perception.online import default_model_path
from ddouble.robot import a1_constants as a1
from ddouble.runs.perceive import PerceiveConfig, run_perceive, write_run_folder
from ddouble.runs.session import SessionConfig


@pytest.fixture(scope="module")
def flat_run(tmp_path_factory):
    assert default_model_path().is_file(), "the shipped model is part of the repository"
    cfg = PerceiveConfig(
        session=SessionConfig(scenario="flat", overrides=("duration_s=3",), snapshots_s=(1.5,))
    )
    result = run_perceive(cfg)
    out = tmp_path_factory.mktemp("run")
    write_run_folder(result, cfg, out)
    return result, out


@pytest.mark.slow
def test_every_pair_after_the_first_window_gets_an_estimate(flat_run):
    result, _ = flat_run
    log, s = result.log, result.summary
    assert s["pairs"] >= 140 and s["double_ahead_pairs"] == 0
    t = log.column("time_s")
    c_hat = np.stack([log.column(f"c_hat_{leg}") for leg in a1.LEGS], axis=1)
    late = t >= 1.0  # the first 26 samples fill the window
    assert np.isfinite(c_hat[late]).mean() > 0.95
    assert ((c_hat[late] >= 0) & (c_hat[late] <= 1)).all()
    assert np.isfinite(log.column("estimate_latency_ms")[late]).mean() > 0.95
    assert s["estimates_logged"] == int(np.isfinite(c_hat).all(axis=1).sum())


@pytest.mark.slow
def test_rigid_ground_gives_no_alarm_and_no_reflex(flat_run):
    s = flat_run[0].summary
    assert max(s[f"c_gt_max_{p}"] for p in a1.PAPER_LEG_NAMES) == 0.0
    assert s["alarms"] == 0 and s["reflex_count"] == 0 and not s["fell"]
    assert s["mae_percent_mean"] < 5.0
    assert np.isfinite(s["stiffness_mae_percent_mean"])


@pytest.mark.slow
def test_run_folder_has_log_plots_pictures_and_a_self_contained_report(flat_run):
    _, out = flat_run
    for name in ("log.parquet", "collapsibility.png", "reflex.png", "discrepancy.png"):
        assert (out / name).is_file(), name
    assert (out / "snapshot_real_01.50s.png").is_file()
    assert (out / "snapshot_double_01.50s.png").is_file()
    page = (out / "report.html").read_text()
    assert page.count("data:image/png;base64,") >= 6
    assert "src='http" not in page and "mae_percent_FR" in page
    # It opens with the pass/fail card, captions its plots, and defines its terms.
    assert page.index("At a glance") < page.index("Headline figures")
    assert "kept out of the pit" in page and "✔ pass" in page
    assert "no collapse in this run" in page  # flat ground: nothing to detect
    assert "reflex threshold 0.2" in page and "<dt>C_gt</dt>" in page
    assert page.count("<h2>") == len(set(__import__("re").findall(r"<h2>(.*?)</h2>", page)))


_LAYOUT_PROBE = """<script>window.addEventListener('load', function () {
  var imgs = Array.from(document.images);
  var out = document.createElement('pre');
  out.id = 'layout-check';
  out.textContent = JSON.stringify({
    images: imgs.length,
    broken: imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); }).length,
    scroll_width: document.documentElement.scrollWidth,
    viewport: document.documentElement.clientWidth,
    window_width: window.innerWidth});
  document.body.appendChild(out);
});</script>"""


def _layout_in_chromium(page: Path, width_px: int) -> dict:
    """Open ``page`` (with a probe script added) in headless Chromium at ``width_px``;
    what the probe saw: images, broken images, page width against the viewport."""
    import re
    import shutil
    import subprocess

    exe = next((shutil.which(n) for n in ("chromium", "chromium-browser") if shutil.which(n)), None)
    if exe is None:
        pytest.skip("no Chromium here (the Debian package `chromium`)")
    probed = page.with_name("report_probe.html")
    probed.write_text(page.read_text().replace("</body>", _LAYOUT_PROBE + "</body>"))
    args = [exe, "--headless", "--no-sandbox", "--disable-gpu", f"--window-size={width_px},900"]
    args += ["--virtual-time-budget=10000", "--dump-dom", probed.as_uri()]
    dom = subprocess.run(args, capture_output=True, text=True, timeout=120).stdout
    found = re.search(r'<pre id="layout-check">([^<]*)</pre>', dom)
    assert found, f"the probe did not run in Chromium: {dom[-300:]!r}"
    return json.loads(found.group(1).replace("&quot;", '"'))


@pytest.mark.slow
@pytest.mark.parametrize("width_px", [1280, 800, 500])  # (headless Chromium's narrowest: 500)
def test_the_report_shows_every_picture_and_never_scrolls_sideways_in_a_browser(flat_run, width_px):
    _, out = flat_run
    seen = _layout_in_chromium(out / "report.html", width_px)
    assert seen["window_width"] == width_px, seen  # the page got the width asked for
    assert seen["images"] >= 6 and seen["broken"] == 0, seen
    assert seen["scroll_width"] <= seen["viewport"], seen  # wide tables scroll by themselves


def test_cli_run_with_a_missing_model_is_a_clear_error(tmp_path, capsys):
    missing = tmp_path / "nope.safetensors"
    code = cli.main(["run", "--scenario", "flat", "--model", str(missing)])
    assert code == 2
    assert str(missing) in capsys.readouterr().err


@pytest.mark.slow
def test_cli_demo_summary_json_is_machine_readable(tmp_path, monkeypatch, flat_run):
    import ddouble.runs.perceive as perceive

    result, _ = flat_run
    monkeypatch.setattr(perceive, "run_perceive", lambda cfg, cb=None, listeners=(): result)
    out = tmp_path / "demo"
    # This test is about the JSON, not perception health: on a loaded machine the fixture's
    # estimator can fall 100 ms behind, and the safe stop would exit 3 (tested elsewhere).
    assert cli.main(["demo", "--out", str(out), "--json", "--allow-perception-loss"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["pairs"] == result.summary["pairs"]
    assert (out / "report.html").is_file()


def test_every_headline_figure_of_the_report_says_what_it_is() -> None:
    import html

    from ddouble.report.html import summary_table
    from ddouble.runs.perceive import HEADLINE_KEYS, HEADLINE_NOTES

    assert set(HEADLINE_KEYS) <= set(HEADLINE_NOTES)
    table = summary_table({"fell": False, "alarms": 3}, HEADLINE_KEYS, HEADLINE_NOTES)
    assert html.escape(HEADLINE_NOTES["fell"]) in table
    assert html.escape(HEADLINE_NOTES["alarms"]) in table


def test_the_live_view_shows_an_eta_from_the_runs_length(capsys) -> None:
    from ddouble.cli._common import live_view

    def work(update):
        update({"sim_time_s": 1.0, "c_hat": [0.0, 0.3, 0.0, 0.0], "source": "script"})
        return 7

    assert live_view(work, "run", total_s=4.0) == 7
    out = capsys.readouterr().out
    assert "ETA" in out and "0.30" in out


def test_a_run_that_could_not_keep_its_pace_says_so_and_how_to_rerun_it() -> None:
    from ddouble.double.summary import loop_overrun

    assert "warnings" not in loop_overrun({"real_loop_mean_ms": 2.1}, 2.0)  # +5 %: in pace
    late = {
        "real_loop_mean_ms": 5.47,
        "perception_lost_s": 1.78,
        "safe_stop_reason": "newest estimate 102 ms old (bound 100 ms)",
    }
    out = loop_overrun(late, 2.0)
    assert out["real_loop_overrun_pct"] == pytest.approx(173.5)
    assert len(out["warnings"]) == 2 and "--real-loop-ms 7" in out["warnings"][1]
    # A stop for another reason (a dead double) gets no such hint: it is not the load.
    for reason in ("the double left the session (at step 900)", "no estimate by 0.6 s"):
        # A dead double, an estimator that never spoke: not the load, no such hint.
        assert len(loop_overrun({**late, "safe_stop_reason": reason}, 2.0)["warnings"]) == 1

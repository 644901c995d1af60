"""Videos rendered after a run from its log (ddouble.report.video, `ddouble export --video`)."""

from __future__ import annotations

from pathlib import Path

import pytest

from ddouble.cli import main
from ddouble.report.video import VideoConfig, frame_rows


def test_frames_take_the_log_row_nearest_each_frame_time():
    rows = [{"time_s": 0.02 * i, "step": 10 * i} for i in range(51)]  # 1 s at 50 Hz
    frames = frame_rows(rows, fps=10.0)
    assert [f["step"] for f in frames] == [50 * k for k in range(11)]
    assert frame_rows([], fps=10.0) == []


def test_video_config_names_the_bad_field():
    with pytest.raises(ValueError, match="fps"):
        VideoConfig(fps=0.0)
    with pytest.raises(ValueError, match="width_px"):
        VideoConfig(width_px=0)


def test_video_config_names_the_bad_field_and_counts_its_workers():
    with pytest.raises(ValueError, match="workers"):
        VideoConfig(workers=-1)
    assert VideoConfig(workers=4).worker_count(frames=100) == 4
    assert VideoConfig(workers=4).worker_count(frames=12) == 1  # not worth the start-up


@pytest.mark.slow
def test_frames_rendered_by_two_processes_are_those_of_one(tmp_path: Path):
    from ddouble.io.table_log import read_log
    from ddouble.report.video import video_of_log

    walk = tmp_path / "walk"
    assert main(["walk", "--scenario", "semi_fr", "--duration", "1.7", "--out", str(walk)]) == 0
    table = read_log(walk / "log.parquet")
    one = video_of_log(table, tmp_path / "one.gif", VideoConfig(workers=1))
    two = video_of_log(table, tmp_path / "two.gif", VideoConfig(workers=2))
    assert VideoConfig(workers=2).worker_count(17) == 2  # (17 frames: two processes ran)
    assert one.read_bytes() == two.read_bytes()


def test_a_walk_log_becomes_an_animated_gif_of_its_robot(tmp_path: Path, capsys):
    from PIL import Image

    walk = tmp_path / "walk"
    assert main(["walk", "--scenario", "semi_fr", "--duration", "0.4", "--out", str(walk)]) == 0
    assert main(["export", "--video", str(walk), "--fps", "10"]) == 0
    assert str(walk / "run.gif") in capsys.readouterr().out
    with Image.open(walk / "run.gif") as gif:
        # 0.38 s of log rows at 10 frames a second: frames at 0, 0.1, 0.2, 0.3 s.
        assert gif.n_frames == 4
        assert gif.size == (VideoConfig().width_px, VideoConfig().height_px)  # one robot


def test_a_video_of_a_missing_log_or_to_an_unknown_format_fails_in_one_line(tmp_path: Path, capsys):
    assert main(["export", "--video", str(tmp_path / "nowhere")]) == 2
    assert "nowhere" in capsys.readouterr().err
    walk = tmp_path / "walk"
    assert main(["walk", "--duration", "0.1", "--out", str(walk)]) == 0
    capsys.readouterr()
    assert main(["export", "--video", str(walk), "--out", str(tmp_path / "x.avi")]) == 2
    err = capsys.readouterr().err
    assert "*.gif or *.mp4" in err and "Traceback" not in err


def test_mp4_without_pyav_says_how_to_get_it(monkeypatch, tmp_path: Path):
    import importlib.util

    from ddouble.report.video import check_video_path

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda name, *a: None if name == "av" else real(name, *a)
    )
    with pytest.raises(ValueError, match=r"ddouble\[video\]"):
        check_video_path(tmp_path / "x.mp4")
    assert check_video_path(tmp_path / "x.gif").suffix == ".gif"


def test_a_walk_log_becomes_an_h264_mp4_of_its_frames(tmp_path: Path):
    av = pytest.importorskip("av")
    walk = tmp_path / "walk"
    assert main(["walk", "--scenario", "semi_fr", "--duration", "0.4", "--out", str(walk)]) == 0
    out = tmp_path / "a.mp4"
    assert main(["export", "--video", str(walk), "--out", str(out), "--fps", "10"]) == 0
    with av.open(str(out)) as container:
        stream = container.streams.video[0]
        assert stream.codec_context.name == "h264"
        frames = list(container.decode(stream))
    assert len(frames) == 4  # as the GIF: frames at 0, 0.1, 0.2, 0.3 s
    assert (frames[0].width, frames[0].height) == (VideoConfig().width_px, VideoConfig().height_px)


def test_walk_video_renders_the_walk_just_run_without_an_out_folder(tmp_path: Path, capsys):
    from PIL import Image

    gif = tmp_path / "walk.gif"
    assert main(["walk", "--duration", "0.3", "--video", str(gif)]) == 0
    assert f"wrote {gif}" in capsys.readouterr().out
    with Image.open(gif) as image:
        assert image.n_frames == 3  # rows to 0.28 s: frames at 0, 0.1, 0.2 s


@pytest.mark.slow
def test_run_video_shows_the_real_robot_and_its_double_side_by_side(tmp_path: Path):
    from PIL import Image

    out = tmp_path / "run"
    gif = tmp_path / "run.gif"
    args = ["run", "--scenario", "semi_fr", "--lockstep", "--duration", "0.5"]
    assert main([*args, "--out", str(out), "--video", str(gif)]) == 0
    with Image.open(gif) as image:
        assert image.size == (2 * VideoConfig().width_px, VideoConfig().height_px)


def test_run_video_without_an_out_folder_is_refused_before_anything_starts(capsys):
    assert main(["run", "--scenario", "flat", "--video", "x.gif"]) == 2
    assert "--video needs --out" in capsys.readouterr().err

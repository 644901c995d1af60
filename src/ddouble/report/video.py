"""Videos of a run, rendered after it from its log (PyBullet's CPU renderer, headless).

Nothing is recorded while the robot runs: the log already holds, at 50 Hz, each robot's
trunk pose (ground truth) and joint angles.  :func:`render_video` rebuilds each side's
world (the real robot's terrain; the double's ideal, rigid one), poses the robot as the
log says, frame by frame, and writes an animated GIF (Pillow) or an H.264 MP4 (PyAV, the
``video`` extra: smaller, and what slides and papers take).  A run's video shows the real robot
and its double side by side; a ``ddouble walk`` log shows its one robot.  Over each
picture: the simulated time, the command's source (``REFLEX`` in red when the reflex
drives), and per foot Ĉ (when the run had an estimator) and C_gt.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ddouble.io.config import positive, positive_int
from ddouble.robot import a1_constants as a1
from ddouble.robot.robots.a1 import A1
from ddouble.robot.spec import RobotSpec

#: Command sources of the log's ``cmd_source`` column (see ``ddouble.sync.protocol``).
_REFLEX_NAME = "reflex"
#: The video formats, by file suffix.
VIDEO_SUFFIXES = (".gif", ".mp4")
MP4_HINT = "writing MP4 needs PyAV: pip install 'ddouble[video]' (or name the file *.gif)"


def check_video_path(path: str | Path) -> Path:
    """``path`` if it names a video this module writes (``.gif``; ``.mp4`` with PyAV
    installed); otherwise a ``ValueError`` that says what to do."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in VIDEO_SUFFIXES:
        raise ValueError(f"--video writes *.gif or *.mp4, not {path.name}")
    if suffix == ".mp4":
        import importlib.util

        if importlib.util.find_spec("av") is None:
            raise ValueError(MP4_HINT)
    return path


@dataclass(frozen=True, kw_only=True)
class VideoConfig:
    """How the video looks.

    Attributes:
        fps: frames per simulated second (the video plays in real time).
        width_px, height_px: size of each side's picture.
        max_frames: refuse to render more than this many frames (a long run: lower fps).
        workers: processes rendering frames at once (0: one per CPU, at most 8; 1: this
            process only).  PyBullet's CPU renderer takes ~0.2 s a picture; the frames come
            out the same whatever the count (tested).
    """

    fps: float = 10.0
    width_px: int = 480
    height_px: int = 300
    max_frames: int = 600
    workers: int = 0

    def __post_init__(self) -> None:
        positive(self, "fps")
        for name in ("width_px", "height_px", "max_frames"):
            positive_int(self, name)
        if not (isinstance(self.workers, int) and self.workers >= 0):
            raise ValueError(f"VideoConfig.workers must be an integer ≥ 0, got {self.workers!r}")

    def worker_count(self, frames: int) -> int:
        """Processes to use for ``frames`` frames (one when parallel start-up would cost
        more than it saves: fewer than 8 frames per extra process)."""
        import os

        n = self.workers or min(os.cpu_count() or 1, 8)
        return max(1, min(n, frames // 8))


def frame_rows(rows: Sequence[Mapping[str, Any]], fps: float) -> list[Mapping[str, Any]]:
    """The log rows nearest to each frame time (0, 1/fps, …, up to the last row)."""
    if not rows:
        return []
    times = np.array([float(r["time_s"]) for r in rows])
    n = int(np.floor((times[-1] - times[0]) * fps + 1e-9)) + 1
    frame_t = times[0] + np.arange(n) / fps
    idx = np.clip(np.searchsorted(times, frame_t - 1e-9), 0, len(rows) - 1)
    return [rows[int(i)] for i in idx]


class _PosedWorld:
    """One side's world (terrain and robot), posed from log rows and photographed."""

    def __init__(self, terrain: Any, robot: RobotSpec) -> None:
        from ddouble.sim.imperfections import Imperfections
        from ddouble.sim.pybullet_world import PyBulletA1, SimConfig

        self.robot = robot
        self.sim = PyBulletA1(SimConfig(), terrain, Imperfections.none())
        self.sim.reset()

    def photograph(self, row: Mapping[str, Any], side: str, cfg: VideoConfig) -> np.ndarray:
        from ddouble.report.robot_scene import quat_from_rpy
        from ddouble.sim.snapshot import render

        sim = self.sim
        pos = np.array([float(row[f"{side}_true_{a}_m"]) for a in "xyz"])
        rpy = [float(row.get(f"{side}_{n}", 0.0)) for n in ("roll_rad", "pitch_rad", "yaw_rad")]
        sim.set_base_pose(pos, np.array(quat_from_rpy(*rpy)))
        columns = self.robot.joint_columns(f"{side}_q_{{joint}}_rad")
        sim.set_joint_angles(np.array([float(row.get(c, 0.0)) for c in columns]))
        return render(sim.client, pos, width_px=cfg.width_px, height_px=cfg.height_px)

    def close(self) -> None:
        self.sim.close()


def _caption(row: Mapping[str, Any], side: str) -> tuple[str, list[str], bool]:
    """(title line, per-foot lines, reflex on) of one side's picture."""
    from ddouble.report.foxglove_io import SOURCE_NAMES

    source = SOURCE_NAMES.get(int(row.get("cmd_source", -1)), "")
    title = f"{side}  t = {float(row['time_s']):.2f} s" + (f"  {source}" if source else "")
    lines = []
    for leg in a1.LEGS:
        parts = []
        c_hat = row.get(f"c_hat_{leg}")
        if side == "real" and c_hat is not None and np.isfinite(c_hat):
            parts.append(f"C^ {float(c_hat):.2f}")
        c_gt = row.get(f"{side}_c_gt_{leg}")
        if c_gt is not None and np.isfinite(c_gt):
            parts.append(f"C_gt {float(c_gt):.2f}")
        if parts:
            lines.append(f"{leg}  " + "  ".join(parts))
    return title, lines, source == _REFLEX_NAME


def _annotate(image: np.ndarray, title: str, lines: list[str], reflex: bool) -> Any:
    from PIL import Image, ImageDraw

    picture = Image.fromarray(image)
    draw = ImageDraw.Draw(picture)
    draw.rectangle((0, 0, picture.width, 16 + 13 * len(lines)), fill=(255, 255, 255))
    draw.text((6, 3), title, fill=(200, 0, 0) if reflex else (0, 0, 0))
    for i, line in enumerate(lines):
        draw.text((6, 17 + 13 * i), line, fill=(30, 30, 30))
    if reflex:
        draw.rectangle((0, 0, picture.width - 1, picture.height - 1), outline=(220, 0, 0), width=4)
    return picture


def render_video(
    rows: Sequence[Mapping[str, Any]],
    out: str | Path,
    terrains: Mapping[str, Any],
    config: VideoConfig | None = None,
    *,
    robot: RobotSpec = A1,
    on_frame: Callable[[int, int], None] | None = None,
) -> Path:
    """Write the video of ``rows`` (run-log rows: ``real_*`` / ``double_*`` columns) to
    ``out``: an animated GIF or an H.264 MP4, by its suffix.

    Args:
        rows: the log's rows.
        out: the ``.gif`` or ``.mp4`` file (its folder is created).
        terrains: side (``real``, ``double``) → its terrain; the sides drawn, left to right.
        config: frame rate and size.
        robot: the robot drawn.
        on_frame: called with (frame index, frame count) before each frame (progress).

    Raises:
        ValueError: no rows, a side without trunk poses in the log, too many frames, an
            output that is neither ``.gif`` nor ``.mp4``, or MP4 without PyAV.
    """
    cfg = config or VideoConfig()
    out = check_video_path(out)
    frames = frame_rows(rows, cfg.fps)
    if not frames:
        raise ValueError("the log has no rows: nothing to film")
    if len(frames) > cfg.max_frames:
        raise ValueError(
            f"{len(frames)} frames at {cfg.fps:g} fps is more than {cfg.max_frames}: "
            "lower the frame rate"
        )
    for side in terrains:
        if f"{side}_true_x_m" not in frames[0]:
            raise ValueError(f"the log has no ground-truth trunk pose of the {side} robot")
    workers = cfg.worker_count(len(frames))
    pictures: list[Any] | None = None
    if workers > 1:
        from concurrent.futures.process import BrokenProcessPool

        try:
            pictures = _render_parallel(frames, terrains, robot, cfg, workers, on_frame)
        except (BrokenProcessPool, OSError) as exc:  # no processes here: render in this one
            import warnings

            warnings.warn(f"parallel rendering failed ({exc}); rendering here", stacklevel=2)
    if pictures is None:
        worlds = {side: _PosedWorld(terrain, robot) for side, terrain in terrains.items()}
        pictures = []
        try:
            for k, row in enumerate(frames):
                if on_frame is not None:
                    on_frame(k, len(frames))
                pictures.append(_frame(worlds, row, cfg))
        finally:
            for world in worlds.values():
                world.close()
    out.parent.mkdir(parents=True, exist_ok=True)
    if out.suffix.lower() == ".mp4":
        write_mp4(pictures, out, cfg.fps)
    else:
        duration_ms = round(1000.0 / cfg.fps)
        pictures[0].save(
            out,
            save_all=True,
            append_images=pictures[1:],
            duration=duration_ms,
            loop=0,
            optimize=False,
        )
    return out


def _frame(worlds: Mapping[str, _PosedWorld], row: Mapping[str, Any], cfg: VideoConfig) -> Any:
    """One video frame: each side's captioned picture, left to right (a PIL image)."""
    from PIL import Image

    panels = [
        _annotate(world.photograph(row, side, cfg), *_caption(row, side))
        for side, world in worlds.items()
    ]
    frame = Image.new("RGB", (cfg.width_px * len(panels), cfg.height_px))
    for i, panel in enumerate(panels):
        frame.paste(panel, (i * cfg.width_px, 0))
    return frame


#: A rendering worker's own worlds (one per process; see :func:`_render_parallel`).
_WORKER_WORLDS: dict[str, _PosedWorld] = {}


def _start_worker(terrains: Mapping[str, Any], robot: RobotSpec) -> None:
    _WORKER_WORLDS.update({side: _PosedWorld(t, robot) for side, t in terrains.items()})


def _render_chunk(rows: list[Mapping[str, Any]], cfg: VideoConfig) -> list[Any]:
    return [_frame(_WORKER_WORLDS, row, cfg) for row in rows]


def _render_parallel(frames, terrains, robot, cfg, workers, on_frame) -> list[Any]:
    """The frames rendered by ``workers`` processes (spawned: each builds its own PyBullet
    worlds once), in order; ``on_frame`` as chunks complete."""
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor

    size = max(1, -(-len(frames) // (4 * workers)))  # ~4 chunks per worker
    chunks = [list(frames[i : i + size]) for i in range(0, len(frames), size)]
    done = 0
    out: list[Any] = []
    with ProcessPoolExecutor(
        workers,
        mp_context=mp.get_context("spawn"),
        initializer=_start_worker,
        initargs=(dict(terrains), robot),
    ) as pool:
        for pictures in pool.map(_render_chunk, chunks, [cfg] * len(chunks)):
            out += pictures
            for _ in pictures:
                if on_frame is not None:
                    on_frame(done, len(frames))
                done += 1
    return out


def write_mp4(pictures: Sequence[Any], out: Path, fps: float) -> None:
    """Encode PIL pictures (all one size) as H.264 in an MP4 at ``fps``.  Odd sizes are
    padded by one pixel (4:2:0 needs even ones).  The bytes are not reproducible: x264's
    output varied between runs of the test suite, even for the same pictures (a GIF is)."""
    from fractions import Fraction

    import av
    from PIL import Image

    width, height = pictures[0].size
    even = (width + width % 2, height + height % 2)
    with av.open(str(out), mode="w", format="mp4") as container:
        stream = container.add_stream(
            "libx264", rate=Fraction(fps).limit_denominator(1000), options={"crf": "23"}
        )
        stream.width, stream.height = even
        stream.pix_fmt = "yuv420p"
        stream.codec_context.thread_count = 1
        for picture in pictures:
            if picture.size != even:
                padded = Image.new("RGB", even)
                padded.paste(picture, (0, 0))
                picture = padded
            frame = av.VideoFrame.from_image(picture)
            for packet in stream.encode(frame):
                container.mux(packet)
        for packet in stream.encode():
            container.mux(packet)


def export_video(
    run: str | Path,
    out: str | Path | None = None,
    config: VideoConfig | None = None,
    on_frame: Callable[[int, int], None] | None = None,
) -> Path:
    """Render a recorded run (the real robot and its double side by side) or a ``ddouble
    walk`` log (its one robot) as an animated GIF or an MP4; return its path.

    Args:
        run: a run folder, a walk's ``--out`` folder, or the log file itself.
        out: the ``.gif`` or ``.mp4`` (default: ``run.gif`` next to the log).
        config: frame rate and size.
        on_frame: progress callback, see :func:`render_video`.

    Raises:
        FileNotFoundError: no log.
        ValueError: the log is unreadable, or not a run's or a walk's.
    """
    from ddouble.io.table_log import read_log
    from ddouble.report import foxglove_io as fx

    path = fx.log_path(Path(run))
    table = read_log(path)
    target = Path(out) if out is not None else path.with_name("run.gif")
    return video_of_log(table, target, config, on_frame, name=str(path))


def video_of_log(
    table: Any,
    out: str | Path,
    config: VideoConfig | None = None,
    on_frame: Callable[[int, int], None] | None = None,
    *,
    name: str = "the log",
) -> Path:
    """:func:`export_video` of a log already read (a ``pyarrow.Table`` with its metadata);
    ``name`` names it in errors."""
    from ddouble.report import foxglove_io as fx
    from ddouble.sim.terrain.model import ideal_terrain

    meta = {k.decode(): v.decode() for k, v in (table.schema.metadata or {}).items()}
    rows = table.to_pylist()
    if fx.is_walk_log(table.column_names, meta):
        rows = [fx.walk_row(r) for r in rows]
        terrains: dict[str, Any] = {"real": fx.walk_terrain(meta)}
    elif "real_true_x_m" in table.column_names:
        real = fx.run_terrain(meta)
        terrains = {"real": real}
        if "double_true_x_m" in table.column_names:
            terrains["double"] = ideal_terrain(real) if real is not None else None
    else:
        raise ValueError(f"{name} is neither a ddouble run log nor a walk log (no trunk poses)")
    return render_video(rows, out, terrains, config, on_frame=on_frame)

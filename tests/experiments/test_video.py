"""`mobitasc run --video`: video.mp4 with a frame per 1/30 s simulated, read back; refused over the EGM link."""

import enum
import json
import math

import imageio_ffmpeg
import numpy as np
import pytest

from mobitasc import cli
from mobitasc.experiments.video import VIDEO, VideoRecorder, VideoSettings, caption
from mobitasc.interface import Feedback
from mobitasc.loop import CycleRecord
from mobitasc.sim import SimConfig, SimWorld, gl_backend

SMALL = VideoSettings(width=160, height=128)


class _Phase(enum.Enum):
    PLACE = "place_descend"


def _record(phase=_Phase.PLACE, can=1, force=(0.5, -0.25, 6.0)) -> CycleRecord:
    zeros = np.zeros(3)
    return CycleRecord(0.0, phase, 4, can, np.array(force), np.zeros(6), zeros, zeros, zeros, None, False, "")


def _frames_in(path) -> list[np.ndarray]:
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    width, height = meta["size"]
    return [np.frombuffer(f, np.uint8).reshape(height, width, 3) for f in reader]


@pytest.fixture(scope="module")
def world():
    return SimWorld(SimConfig(), seed=0)


def test_the_caption_names_the_state_the_can_and_the_force():
    lines = caption(_record(), 12.3456)
    assert lines[0] == "t  12.35 s   state place_descend   can 1"
    assert lines[1] == "contact force  x  +0.50  y  -0.25  z  +6.00  |F|  6.03 N"  # sqrt(0.25 + 0.0625 + 36)
    assert "state pick_descend" in caption(_record(phase="pick_descend"), 0.0)[0]  # the state's name as a str


def test_a_frame_per_thirtieth_of_a_simulated_second(world, tmp_path):
    recorder = VideoRecorder(world, tmp_path / VIDEO, None, SMALL)
    period, cycles = 0.004, 250  # 1.0 s
    for index in range(1, cycles + 1):
        recorder.cycle(_record(), Feedback(index * period, np.zeros(7), []))
    summary = recorder.close()
    expected = math.floor(cycles * period * SMALL.fps + 1e-9) + 1  # t = 0, 1/30, ..., 1 s
    frames, seconds = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / VIDEO))
    assert summary["frames"] == frames == expected == 31
    assert seconds == pytest.approx(expected / SMALL.fps, abs=0.05)
    assert not (tmp_path / (VIDEO + ".tmp")).exists()
    first = _frames_in(tmp_path / VIDEO)[0].astype(float)
    assert first.shape == (SMALL.height, SMALL.width, 3)
    # The caption's box darkens the top left; the lit scene is bright elsewhere.
    assert first[:10, :40].mean() < 0.6 * first[SMALL.height // 2 :].mean()


def test_a_render_fault_stops_the_video_and_keeps_its_frames(world, tmp_path, monkeypatch):
    recorder = VideoRecorder(world, tmp_path / VIDEO, None, SMALL)
    render, calls = recorder._renderer.render, []

    def failing(data):
        calls.append(data)
        if len(calls) > 4:
            raise RuntimeError("GL lost")
        return render(data)

    monkeypatch.setattr(recorder._renderer, "render", failing)
    for index in range(1, 101):
        recorder.cycle(_record(), Feedback(index * 0.004, np.zeros(7), []))
    summary = recorder.close()
    assert summary["frames"] == 4 and summary["error"] == "RuntimeError: GL lost"
    assert len(calls) == 5  # nothing rendered after the fault
    assert imageio_ffmpeg.count_frames_and_secs(str(tmp_path / VIDEO))[0] == 4


def test_video_over_the_egm_link_is_refused(tmp_path, capsys):
    assert cli.main(["run", "--video", "--link", "egm", "--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert error == "mobitasc run: --video: link = 'egm'; the video renders the in-process world (--link inproc)\n"
    assert not any(tmp_path.iterdir())


def test_without_offscreen_opengl_the_run_is_refused_before_it_starts(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(gl_backend, "_chosen", None)
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(gl_backend, "egl_works", lambda: False)
    monkeypatch.setattr(gl_backend, "osmesa_installed", lambda: False)
    assert cli.main(["run", "--video", "--out", str(tmp_path)]) == 2
    error = capsys.readouterr().err
    assert error.startswith("mobitasc run: no offscreen OpenGL: EGL does not start and OSMesa is not installed")
    assert error.count("\n") == 1
    assert not any(tmp_path.iterdir())  # nothing ran


@pytest.mark.episode
def test_run_video_writes_the_episode_s_frames(tmp_path):
    rc = cli.main(["run", "--video", "--set", "cans.count=1", "--set", "time_limit=1", "--out", str(tmp_path)])
    assert rc == 1  # the time limit ends the task before the can is placed
    metrics = json.loads((tmp_path / "metrics.json").read_text())
    frames, _ = imageio_ffmpeg.count_frames_and_secs(str(tmp_path / VIDEO))
    assert frames == metrics["video"]["frames"] == math.floor(metrics["sim_time_s"] * 30.0 + 1e-9) + 1
    assert metrics["video"]["error"] is None

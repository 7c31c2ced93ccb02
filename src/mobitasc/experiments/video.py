"""The episode's video (``mobitasc run --video``): offscreen frames of the world, the state and forces written on them.

A :class:`VideoRecorder` sits beside the run's log as a :class:`~mobitasc.loop.CycleLog`: at
each cycle whose feedback reaches the next frame time (``fps`` frames per simulated second) it
renders the in-process world (:class:`~mobitasc.sim.render.OffscreenRenderer`), writes the time,
the strategy's state, the can and the sensed contact force on the frame, and hands it to ffmpeg
(``imageio-ffmpeg``, the ``video`` extra). The video is written to ``video.mp4.tmp`` and renamed
when it closes: an MP4 cut short has no index and plays nowhere. A rendering or encoding fault
during the episode stops the video, not the episode (the metrics' ``video.error`` says why).
"""

from __future__ import annotations

import dataclasses
import logging
import pathlib
import time

import numpy as np
from PIL import Image, ImageDraw, ImageFont

from mobitasc.errors import RenderError, ScenarioError
from mobitasc.interface import Feedback
from mobitasc.loop import CycleLog, CycleRecord
from mobitasc.sim.render import OffscreenRenderer

log = logging.getLogger(__name__)

VIDEO = "video.mp4"  # its name in the output directory


@dataclasses.dataclass(frozen=True)
class VideoSettings:
    """The video's size and rate; the defaults are what ``--video`` writes."""

    width: int = 640
    height: int = 480
    fps: float = 30.0  # frames per simulated second, played at the same rate
    samples: int = 4  # multisampling (anti-aliasing) of the frame buffer
    # The lamp's shadows more than double a frame's cost in a software renderer (llvmpipe).
    shadows: bool = False
    quality: int = 7  # ffmpeg's libx264 quality, 0-10


def check_video(link: str, out: pathlib.Path | None) -> None:
    """Raise ScenarioError if an episode over ``link`` writing to ``out`` cannot have a video."""
    if link != "inproc":
        raise ScenarioError(f"--video: link = {link!r}; the video renders the in-process world (--link inproc)")
    if out is None:
        raise ScenarioError("--video: needs an output directory for video.mp4")


def caption(record: CycleRecord, time_s: float) -> list[str]:
    """The lines written on a frame: time, state and can; the sensed contact force."""
    state = getattr(record.phase, "value", record.phase)
    force = np.asarray(record.contact_force, dtype=float)
    return [
        f"t {time_s:6.2f} s   state {state}   can {record.can}",
        f"contact force  x {force[0]:+6.2f}  y {force[1]:+6.2f}  z {force[2]:+6.2f}  |F| {np.linalg.norm(force):5.2f} N",
    ]


class VideoRecorder:
    """Renders ``world`` into ``path`` as the run's records come; wraps the run's own log ``inner``."""

    def __init__(self, world, path: pathlib.Path, inner: CycleLog | None, settings: VideoSettings = VideoSettings()):
        import imageio_ffmpeg  # the video extra; imported only for a video

        self.path = path
        self.settings = settings
        self.inner = inner
        self.frames = 0
        self.error: str | None = None
        self.wall_s = 0.0  # spent rendering and encoding
        self._world = world
        self._next_frame = 0.0
        start = time.perf_counter()
        self._renderer = OffscreenRenderer(
            world.model, settings.width, settings.height, samples=settings.samples, shadows=settings.shadows
        )
        self._font = ImageFont.load_default(size=max(12, settings.height // 30))  # Pillow's own, scalable
        self._partial = path.with_name(path.name + ".tmp")
        try:
            self._writer = imageio_ffmpeg.write_frames(
                str(self._partial),
                (settings.width, settings.height),
                fps=settings.fps,
                quality=settings.quality,
                macro_block_size=16,
                output_params=["-f", "mp4"],  # the name ends in .tmp: say the container
            )
            self._writer.send(None)  # starts ffmpeg
        except Exception as error:
            self._renderer.close()
            raise RenderError(f"{VIDEO}: ffmpeg does not start: {error}") from error
        self.wall_s += time.perf_counter() - start

    # --- the CycleLog protocol, passed on to the run's own log
    def feedback(self, feedback: Feedback) -> None:
        if self.inner is not None:
            self.inner.feedback(feedback)

    def cycle(self, record: CycleRecord, feedback: Feedback) -> None:
        if self.inner is not None:
            self.inner.cycle(record, feedback)
        if self._writer is None or feedback.time + 1e-9 < self._next_frame:
            return
        start = time.perf_counter()
        try:
            frame = self._annotate(self._renderer.render(self._world.data), caption(record, feedback.time))
            self._writer.send(np.ascontiguousarray(frame))
            self.frames += 1
        except Exception as error:  # a video fault must not end the episode
            log.exception("video stopped")
            self.error = f"{type(error).__name__}: {error}"
            self._close_writer()
        self._next_frame = self.frames / self.settings.fps
        self.wall_s += time.perf_counter() - start

    def _annotate(self, pixels: np.ndarray, lines: list[str]) -> np.ndarray:
        image = Image.fromarray(pixels)
        draw = ImageDraw.Draw(image, "RGBA")
        pad, step = self._font.size // 2, int(1.3 * self._font.size)
        width = max(draw.textlength(line, font=self._font) for line in lines)
        draw.rectangle((0, 0, width + 2 * pad, 2 * pad + step * len(lines)), fill=(0, 0, 0, 150))
        for index, line in enumerate(lines):
            draw.text((pad, pad + index * step), line, font=self._font, fill=(255, 255, 255, 255))
        return np.asarray(image)

    def _close_writer(self) -> None:
        writer, self._writer = self._writer, None
        if writer is not None:
            try:
                writer.close()
            except Exception as error:
                self.error = self.error or f"{type(error).__name__}: {error}"

    def close(self) -> dict:
        """Finish the file (renamed to ``path`` when it has frames) and free the renderer; the video's metrics."""
        start = time.perf_counter()
        self._close_writer()
        self._renderer.close()
        if self.frames and self._partial.exists():
            self._partial.replace(self.path)
        else:
            self._partial.unlink(missing_ok=True)
        self.wall_s += time.perf_counter() - start
        return {"frames": self.frames, "fps": self.settings.fps, "wall_s": self.wall_s, "error": self.error}

"""Frames to a video file: GIF with Pillow, MP4 with imageio's ffmpeg; and Gymnasium's `RecordVideo` on it.

`RecordVideo` is Gymnasium's wrapper (same arguments, same triggers and file names), writing its videos with
imageio's ffmpeg, which this package depends on, instead of moviepy, which Gymnasium's needs and which
cannot be installed beside this package's Pillow:

    env = RecordVideo(gym.make("safenav:SafeNav/FinalEnv-v0", render_mode="rgb_array"), "videos")
"""

from __future__ import annotations

import os
from pathlib import Path

import gymnasium as gym


def write_video(frames: list, out: str | Path, fps: float) -> None:
    """GIF with Pillow, MP4 with imageio's ffmpeg (H.264); a file appears only once it is complete."""
    import tempfile

    out = Path(out)
    # The temporary file keeps the suffix: ffmpeg picks the container by it.
    fd, name = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix, dir=out.parent if str(out.parent) else ".")
    os.close(fd)
    tmp = Path(name)
    try:
        if out.suffix.lower() == ".gif":
            from PIL import Image

            images = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for f in frames]
            # GIF counts time in hundredths of a second; one frame lasts 1/fps of a second.
            images[0].save(tmp, format="GIF", save_all=True, append_images=images[1:], loop=0,
                           duration=max(20, round(1000 / fps)), optimize=True, disposal=1)
        else:
            import imageio.v2 as imageio

            # H.264 in yuv420p (imageio's default pixel format): plays in browsers and on GitHub.
            with imageio.get_writer(tmp, format="FFMPEG", mode="I", fps=fps, codec="libx264",
                                    macro_block_size=8) as writer:
                for f in frames:
                    writer.append_data(f)
        umask = os.umask(0)
        os.umask(umask)
        tmp.chmod(0o666 & ~umask)
        os.replace(tmp, out)
    finally:
        tmp.unlink(missing_ok=True)


class RecordVideo(gym.wrappers.RecordVideo):
    """Gymnasium's `RecordVideo`, its videos written by `write_video` (MP4, H.264) rather than moviepy."""

    def __init__(self, env: gym.Env, video_folder: str, **kwargs) -> None:
        try:
            super().__init__(env, video_folder, **kwargs)
        except gym.error.DependencyNotInstalled:
            # Gymnasium's last step checks for moviepy, which this wrapper does not use; everything else is set.
            if not hasattr(self, "recorded_frames"):
                raise

    def stop_recording(self) -> None:
        assert self.recording, "stop_recording was called, but no recording was started"
        if self.recorded_frames:
            write_video(self.recorded_frames, os.path.join(self.video_folder, f"{self._video_name}.mp4"),
                        self.frames_per_sec)
        self.recorded_frames = []
        self.recording = False
        self._video_name = None

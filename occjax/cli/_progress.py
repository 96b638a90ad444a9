"""Progress on stderr for long commands: what is happening (decoding, compiling, solving) and how
far it got. On a terminal the frame counter updates in place; otherwise only stage lines are
written (logs stay short). stdout is left alone (``--json`` documents stay clean)."""

from __future__ import annotations

import sys
import time


class Progress:
    """``stage(text)`` starts a stage (and ends the previous one with its duration);
    ``frames(rec, label)`` wraps a recording so that streaming its frames counts them;
    ``done()`` ends the last stage. ``enabled=False`` makes every call a no-op."""

    def __init__(self, enabled: bool = True, stream=None):
        self.enabled = enabled
        self.stream = stream if stream is not None else sys.stderr
        self.tty = bool(getattr(self.stream, "isatty", lambda: False)())
        self._stage = self._label = None
        self._t0 = 0.0
        self._t_start = time.perf_counter()

    def _write(self, text: str) -> None:
        self.stream.write(text)
        self.stream.flush()

    def stage(self, text: str, label: str | None = None) -> None:
        """Start a stage described by ``text``; its end line says ``label`` (default ``text``)."""
        if not self.enabled:
            return
        self._end()
        self._stage, self._label, self._t0 = text, label or text, time.perf_counter()
        self._write(f"occjax: {text} ...\n" if not self.tty else f"occjax: {text} ...")

    def _end(self) -> None:
        if self._stage is None:
            return
        dt = time.perf_counter() - self._t0
        end = f"occjax: {self._label}: {dt:.1f} s"
        self._write(f"\r{end}\x1b[K\n" if self.tty else end + "\n")
        self._stage = None

    def count(self, i: int, n: int) -> None:
        if self.enabled and self.tty and self._stage is not None:
            self._write(f"\roccjax: {self._stage} ... {i}/{n}")

    def done(self) -> None:
        if self.enabled:
            self._end()

    def frames(self, rec, label: str):
        """A view of ``rec`` whose ``iter_frames`` reports '<label> frame i/N' on a terminal."""
        return _CountingRecording(rec, self, label)


class _CountingRecording:
    def __init__(self, rec, progress: Progress, label: str):
        self._rec, self._p, self._label = rec, progress, label

    def __getattr__(self, name):
        return getattr(self._rec, name)

    def iter_frames(self):
        n = self._rec.n_frames
        for k, item in enumerate(self._rec.iter_frames(), start=1):
            yield item
            self._p.count(k, n)

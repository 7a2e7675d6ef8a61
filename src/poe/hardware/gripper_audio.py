"""The gripper's audio: N speaker drives out, N arrays (or one interface) in, one sample clock.

:class:`GripperAudio` is a :class:`~poe.hardware.microphones.DuplexAudio` on
:meth:`GripperAudioConfig.duplex_config`: its input stream records every finger's six microphones
(finger order) and the N loopbacks (each finger's reference), and plays the N drives of the
excitation scheme (:meth:`GripperAudioConfig.excitation_loop`) on outputs 0..N-1 of the same device,
or, with ``output_devices``, each finger's drive through its own ``sounddevice.OutputStream``
(several devices; their clocks are not the input's, which the transfer features do not need: each
finger's reference is what its loopback recorded). :meth:`GripperAudio.clip` and
:meth:`GripperAudio.background` return ``(recording (N * 6, n), references (N, n))``; with
``slots`` the windows start on a loop boundary, so that every clip starts at slot phase 0 (the
output and input counters of one duplex stream advance together; the device latency is left to
``excitation.slot_guard``).
"""

from __future__ import annotations

import logging

import numpy as np

from .._optional import require_package
from .gripper import GripperAudioConfig
from .microphones import AudioError, AudioOverflowError, DuplexAudio

__all__ = ["GripperAudio"]

logger = logging.getLogger(__name__)


class GripperAudio(DuplexAudio):
    """N drives and N arrays (see the module doc).

    Parameters
    ----------
    config : GripperAudioConfig
    stream_factory : callable, optional
        The input (duplex) stream, as :class:`DuplexAudio`'s.
    output_factory : callable, optional
        ``output_factory(device=..., callback=..., samplerate=..., blocksize=..., dtype=..., channels=1)``
        for each of ``output_devices`` (default ``sounddevice.OutputStream``).
    """

    def __init__(self, config: GripperAudioConfig, *, buffer_s: float = 4.0, stream_factory=None,
                 output_factory=None) -> None:
        if not isinstance(config, GripperAudioConfig):
            raise TypeError(f"config: expected a GripperAudioConfig, got {type(config).__name__}")
        super().__init__(config.duplex_config(), buffer_s=buffer_s, stream_factory=stream_factory)
        self.gripper_config = config
        self.drives = config.excitation_loop()             # (L, N)
        if config.output_devices:
            self._excitation = np.zeros((len(self.drives), 1), np.float32)
        else:
            self._excitation = self.drives
        self._output_factory = output_factory
        self._outputs: list = []

    # -- several output devices -----------------------------------------------------------------
    def _output_callback(self, i: int):
        drive, pos = self.drives[:, i], [0]

        def callback(outdata, frames, time_info, status):
            idx = (pos[0] + np.arange(frames)) % len(drive)
            out = drive[idx]
            outdata[:, 0] = np.round(out * 32767).astype(np.int16) if outdata.dtype == np.int16 else out
            pos[0] = (pos[0] + frames) % len(drive)
        return callback

    def start(self) -> "GripperAudio":
        if self.running:
            return self
        super().start()
        try:
            for i, dev in enumerate(self.gripper_config.output_devices):
                kw = dict(callback=self._output_callback(i), samplerate=self.config.sr, blocksize=self.config.blocksize,
                          dtype=self.config.dtype, channels=1)
                if self._output_factory is None:
                    sd = require_package("sounddevice", extra="hardware", purpose="playing the speakers")
                    try:
                        out = sd.OutputStream(device=dev, latency=self.config.latency, **kw)
                    except sd.PortAudioError as exc:
                        raise AudioError(f"cannot open output device {dev!r} (finger {i}'s speaker): {exc}") from exc
                else:
                    out = self._output_factory(device=dev, **kw)
                out.start()
                self._outputs.append(out)
        except BaseException:
            self.stop()
            raise
        g = self.gripper_config
        logger.info("gripper drives: scheme %s, %d speakers on %s", g.excitation.scheme, g.n_fingers,
                    f"devices {list(g.output_devices)}" if g.output_devices else f"outputs 0..{g.n_fingers - 1}")
        return self

    def stop(self) -> None:
        outs, self._outputs = self._outputs, []
        try:
            for out in outs:
                try:
                    out.stop()
                finally:
                    out.close()
        finally:
            super().stop()

    # -- recording --------------------------------------------------------------------------------
    def _aligned_start(self, settle_s: float) -> int:
        with self._cond:
            start = self._total + int(round(settle_s * self.config.sr))
        if self.gripper_config.excitation.scheme == "slots":   # the next loop boundary: slot phase 0
            L = len(self.drives)
            start = -(-start // L) * L
        return start

    def window(self, n: int, *, settle_s: float | None = None, allow_overflow: bool = False):
        """``(recording (N * 6, n), references (N, n))`` of the next ``n`` samples (see the module doc).

        Raises
        ------
        AudioOverflowError
            An input overflow inside the window (unless ``allow_overflow``).
        """
        cfg = self.config
        if n < 1 or n > self.capacity:
            raise ValueError(f"n: expected 1..{self.capacity} samples, got {n}")
        start = self._aligned_start(cfg.settle_s if settle_s is None else settle_s)
        with self._cond:
            wait = (start + n - self._total) / cfg.sr
        self._wait_for(start + n, timeout_s=2.0 + 2.0 * max(wait, 0.0))
        with self._cond:
            lost = [f for f in self._overflow_frames if start <= f <= start + n]
            rows = self._copy(start, n)
        if lost and not allow_overflow:
            raise AudioOverflowError(f"{len(lost)} input overflow(s) inside the recorded window of {n} samples; "
                                     "samples were lost (increase audio.latency or reduce the load)")
        return self._split(rows, True)

    def clip(self):
        """One clip: ``(recording (N * 6, n_clip), references (N, n_clip))``."""
        return self.window(self.config.clip_samples)

    def background(self, *, with_reference: bool = True):
        """The start-up background, ``background_s`` long: ``(recording, references)``."""
        return self.window(self.config.background_samples)

    def latest_window(self, n: int):
        """The most recent ``n`` samples ending on a loop boundary for ``slots`` (else at the newest
        sample): ``(recording, references, end_frame)``; waits until they exist."""
        L = len(self.drives) if self.gripper_config.excitation.scheme == "slots" else 1
        self._wait_for(n + L, timeout_s=2.0 + 2.0 * (n + L) / self.config.sr)
        with self._cond:
            end = (self._total // L) * L
            rows = self._copy(end - n, n)
        return (*self._split(rows, True), end)

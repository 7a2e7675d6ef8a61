"""Speaker excitation and the six-microphone array through one duplex stream.

:class:`DuplexAudio` opens a PortAudio duplex stream (``sounddevice``) on the
array's device: the callback loops the excitation (white noise or a chirp, from
:class:`~poe.hardware.config.AudioConfig`) on the base speaker and stores the
microphone channels picked by ``channel_map`` (the ReSpeaker 6-mic array
exposes 8 input channels) and the speaker-drive channels ``reference_channels`` (the
array's two playback-loopback channels by default; on another interface, the speaker drive
wired into a spare input) in a ring buffer. ``with_reference=True`` on :meth:`DuplexAudio.record`,
:meth:`~DuplexAudio.background`, :meth:`~DuplexAudio.latest` and :meth:`~DuplexAudio.read_since` also
returns the reference ``(r, n)`` of the same samples.  :meth:`DuplexAudio.record` returns
the next ``n`` samples after the call; :meth:`DuplexAudio.background` the 1.0 s
start-up recording.  Input overflows are counted per sample window and raise
:class:`AudioOverflowError` when a recorded clip contains one (they are never
silently dropped); output underflows are counted and logged.

Any object with the ``sounddevice.Stream`` interface (``start``, ``stop``,
``close``, calling ``callback(indata, outdata, frames, time, status)``) can be
passed as ``stream_factory``; :class:`ReplayStream` is one that plays a
recording back (for ``poe-live`` on recorded audio and where no audio device
exists).
"""

from __future__ import annotations

import collections
import logging
import threading
import time

import numpy as np

from .._optional import require_package
from .config import AudioConfig

__all__ = [
    "AudioError",
    "AudioOverflowError",
    "make_excitation",
    "find_device",
    "DuplexAudio",
    "ReplayStream",
]

logger = logging.getLogger(__name__)


class AudioError(RuntimeError):
    """The audio device cannot be found/opened or the stream stopped delivering."""


class AudioOverflowError(AudioError):
    """Input samples were lost (overflow) inside a recorded window."""


def make_excitation(config: AudioConfig, n_samples: int | None = None) -> np.ndarray:
    """One period of the speaker signal.

    White noise: ``n_samples`` (default 1 s) of seeded Gaussian noise, clipped at
    3 sigma and scaled to ``amplitude``.  Chirp: a logarithmic sweep from
    ``chirp_f0`` to ``chirp_f1`` over ``chirp_period_s``.  ``"none"``: silence.

    Returns
    -------
    (n, output_channels) float32 in [-1, 1]
    """
    sr = config.sr
    if config.excitation == "chirp":
        from scipy.signal import chirp

        n = int(round(config.chirp_period_s * sr))
        t = np.arange(n) / sr
        mono = chirp(t, config.chirp_f0, config.chirp_period_s, config.chirp_f1, method="logarithmic")
    else:
        n = sr if n_samples is None else int(n_samples)
        if config.excitation == "white":
            mono = np.clip(np.random.default_rng(config.seed).standard_normal(n) / 3.0, -1, 1)
        else:
            mono = np.zeros(n)
    mono = (config.amplitude * mono).astype(np.float32)
    return np.repeat(mono[:, None], config.output_channels, axis=1)


def find_device(config: AudioConfig) -> int | None:
    """PortAudio index of ``config.device`` (index or name substring) with enough channels.

    Raises
    ------
    AudioError
        Naming the available devices when none matches.
    """
    sd = require_package("sounddevice", extra="hardware", purpose="recording the microphones")
    devices = list(sd.query_devices())
    listing = "; ".join(f"{i}: {d['name']} ({d['max_input_channels']} in, {d['max_output_channels']} out)"
                        for i, d in enumerate(devices)) or "none"
    if config.device is None:
        candidates = [sd.default.device[0]] if sd.default.device[0] is not None and sd.default.device[0] >= 0 else []
    elif isinstance(config.device, int):
        candidates = [config.device] if 0 <= config.device < len(devices) else []
    else:
        candidates = [i for i, d in enumerate(devices) if config.device.lower() in d["name"].lower()]
    for i in candidates:
        d = devices[i]
        if d["max_input_channels"] >= config.input_channels and d["max_output_channels"] >= config.output_channels:
            return i
    raise AudioError(
        f"no audio device {config.device!r} with {config.input_channels} input and {config.output_channels} "
        f"output channels; available: {listing}"
    )


class ReplayStream:
    """A stand-in for ``sounddevice.Stream`` that plays a recording into the callback.

    Clearly not a sound card: it exists for replaying recorded sessions
    (``poe-live --replay``) and for machines where PortAudio opens no device.

    Parameters
    ----------
    recording : (n, channels) array
        What the "device" delivers as input, looped.
    samplerate : int
    blocksize : int
    callback : callable
        ``callback(indata, outdata, frames, time, status)``.
    output_channels : int
    realtime : bool
        Deliver blocks at the sample rate (True) or as fast as the callback runs.
    dtype : numpy dtype of ``indata``
    speed : float
        With ``realtime``, deliver at ``speed`` times the sample rate.
    """

    is_fake = True

    def __init__(self, recording, samplerate: int, blocksize: int, callback, output_channels: int = 1,
                 realtime: bool = True, dtype="int16", speed: float = 1.0) -> None:
        rec = np.asarray(recording)
        if rec.ndim != 2 or len(rec) == 0:
            raise ValueError(f"recording: expected shape (n, channels), got {rec.shape}")
        self.recording = rec.astype(dtype)
        self.samplerate, self.blocksize = int(samplerate), int(blocksize) or 256
        self.callback = callback
        self.output_channels = output_channels
        self.realtime = realtime
        if speed <= 0:
            raise ValueError(f"speed: expected > 0, got {speed}")
        self.speed = float(speed)
        self.played: list[np.ndarray] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.active = False
        self.t0: float | None = None   # monotonic start of the replay clock

    def _run(self) -> None:
        n, pos, k = len(self.recording), 0, 0
        self.t0 = time.monotonic()
        outdata = np.zeros((self.blocksize, self.output_channels), np.float32)
        while not self._stop.is_set():
            if self.realtime:   # block k is due when its last sample has been "recorded": at t0 + (k + 1) blocks
                delay = self.t0 + (k + 1) * self.blocksize / (self.samplerate * self.speed) - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
            else:
                time.sleep(0)
            idx = (pos + np.arange(self.blocksize)) % n
            indata = self.recording[idx]
            outdata[:] = 0
            self.callback(indata, outdata, self.blocksize, None, 0)
            if len(self.played) < 64:
                self.played.append(outdata.copy())
            pos, k = (pos + self.blocksize) % n, k + 1

    def due_time(self, frame: int) -> float | None:
        """``time.monotonic()`` at which a sound card would deliver sample ``frame`` (0-based since
        :meth:`start`): the end of its block on the replay clock; None unless ``realtime`` and started.
        A replay thread that is late (a busy machine, the GIL) delivers after this time: latencies
        measured from it include that delay."""
        if not self.realtime or self.t0 is None:
            return None
        return self.t0 + (int(frame) // self.blocksize + 1) * self.blocksize / (self.samplerate * self.speed)

    def start(self) -> None:
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="ReplayStream", daemon=True)
        self._thread.start()
        self.active = True

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(5)
        self.active = False

    def close(self) -> None:
        self.stop()


class DuplexAudio:
    """Play the excitation and record the mapped microphones continuously.

    Parameters
    ----------
    config : AudioConfig
    buffer_s : float
        Seconds of microphone audio kept in the ring buffer.
    stream_factory : callable, optional
        ``stream_factory(callback=..., samplerate=..., blocksize=..., dtype=..., channels=(in, out))``
        returning a started-or-startable stream; default ``sounddevice.Stream`` on
        :func:`find_device`.

    Attributes
    ----------
    input_overflows, output_underflows : int
        Counts since :meth:`start`.
    speaker_on : bool
        True (default): the output plays the excitation; False: it plays zeros (room silence, the
        repeatability protocol), the excitation's phase running on.
    """

    def __init__(self, config: AudioConfig, buffer_s: float = 4.0, stream_factory=None) -> None:
        self.config = config
        self.capacity = int(max(buffer_s, 2 * config.background_s + 1) * config.sr)
        self._map = np.asarray(tuple(config.channel_map) + tuple(config.reference_channels), dtype=np.int64)
        self._buf = np.zeros((self.capacity, len(self._map)), dtype=config.dtype)
        self._total = 0  # frames received since start
        self._arrivals: collections.deque = collections.deque(maxlen=4096)  # (end frame, monotonic s) per block
        self._overflow_frames: list[int] = []  # frame counter at each input overflow
        self.input_overflows = 0
        self.output_underflows = 0
        self._excitation = make_excitation(config)
        self._out_pos = 0
        self.speaker_on = True   # False: the output is silent (room silence); the excitation's phase runs on
        self._cond = threading.Condition()
        self._factory = stream_factory
        self._stream = None
        self._error: BaseException | None = None

    # -- stream ---------------------------------------------------------------------------------
    def _callback(self, indata, outdata, frames, time_info, status) -> None:
        try:
            if status:
                if getattr(status, "input_overflow", False):
                    with self._cond:
                        self.input_overflows += 1
                        self._overflow_frames.append(self._total)
                if getattr(status, "output_underflow", False):
                    self.output_underflows += 1
            exc = self._excitation
            idx = (self._out_pos + np.arange(frames)) % len(exc)
            out = exc[idx]
            if outdata.dtype == np.int16:
                out = np.round(out * 32767).astype(np.int16)
            outdata[:] = out[:, : outdata.shape[1]] if self.speaker_on else 0
            self._out_pos = (self._out_pos + frames) % len(exc)
            mics = np.asarray(indata)[:, self._map]
            with self._cond:
                start = self._total % self.capacity
                end = start + frames
                if end <= self.capacity:
                    self._buf[start:end] = mics
                else:
                    cut = self.capacity - start
                    self._buf[start:] = mics[:cut]
                    self._buf[: end - self.capacity] = mics[cut:]
                self._total += frames
                self._arrivals.append((self._total, time.monotonic()))
                self._cond.notify_all()
        except BaseException as exc:  # never let an exception kill PortAudio's thread silently
            self._error = exc
            raise

    @property
    def running(self) -> bool:
        """Whether the stream is open (between :meth:`start` and :meth:`stop`)."""
        return self._stream is not None

    def start(self) -> "DuplexAudio":
        """Open and start the stream."""
        if self._stream is not None:
            return self
        cfg = self.config
        kwargs = dict(callback=self._callback, samplerate=cfg.sr, blocksize=cfg.blocksize,
                      dtype=cfg.dtype, channels=(cfg.input_channels, cfg.output_channels))
        if self._factory is None:
            sd = require_package("sounddevice", extra="hardware", purpose="recording the microphones")
            device = find_device(cfg)
            try:
                stream = sd.Stream(device=device, latency=cfg.latency, **kwargs)
            except sd.PortAudioError as exc:
                raise AudioError(f"cannot open audio device {device} ({cfg.device!r}): {exc}") from exc
        else:
            stream = self._factory(**kwargs)
        self._stream = stream
        self._total, self.input_overflows, self.output_underflows = 0, 0, 0
        self._overflow_frames.clear()
        stream.start()
        logger.info("audio duplex stream started: %d Hz, %d in (mics %s), %d out, excitation %s",
                    cfg.sr, cfg.input_channels, list(cfg.channel_map), cfg.output_channels, cfg.excitation)
        return self

    def stop(self) -> None:
        """Stop and close the stream (idempotent)."""
        stream, self._stream = self._stream, None
        if stream is not None:
            try:
                stream.stop()
            finally:
                stream.close()
            if self.input_overflows or self.output_underflows:
                logger.warning("audio stream had %d input overflows and %d output underflows",
                               self.input_overflows, self.output_underflows)

    def __enter__(self) -> "DuplexAudio":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()

    # -- reading ---------------------------------------------------------------------------------
    @property
    def frames_received(self) -> int:
        return self._total

    def arrival_time(self, frame: int) -> float | None:
        """``time.monotonic()`` when sample ``frame`` (0-based, since start) arrived: the callback time of
        the block that carried it (None if it is not among the last 4096 blocks); for a real-time
        replay (:meth:`ReplayStream.due_time`) the time the replay clock says it was due, so that a
        late replay thread counts as latency instead of hiding it."""
        due = getattr(self._stream, "due_time", None)
        if due is not None:
            t = due(frame)
            if t is not None:
                return t
        found = None
        with self._cond:   # newest blocks first: the live loop asks about the newest samples
            for end, t in reversed(self._arrivals):
                if end <= frame:
                    break
                found = t
        return found

    def _wait_for(self, frame: int, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        with self._cond:
            while self._total < frame:
                if self._error is not None:
                    raise AudioError(f"audio callback failed: {self._error!r}") from self._error
                if self._stream is None:
                    raise AudioError("audio stream is not running")
                left = deadline - time.monotonic()
                if left <= 0:
                    raise AudioError(
                        f"audio stream delivered {self._total} of {frame} frames within {timeout_s:.1f} s; "
                        "is the device still connected?"
                    )
                self._cond.wait(min(left, 0.1))

    @property
    def has_reference(self) -> bool:
        """Whether the speaker drive is recorded (``audio.reference_channels`` is not empty)."""
        return self.config.n_reference > 0

    def _copy(self, start: int, n: int) -> np.ndarray:
        if self._total - start > self.capacity:
            raise AudioError(f"requested audio is older than the {self.capacity}-frame ring buffer")
        idx = (start + np.arange(n)) % self.capacity
        return self._buf[idx].T.copy()

    def _split(self, rows: np.ndarray, with_reference: bool):
        """Microphones ``(n_mics, n)``, or ``(mics, reference (r, n))`` with ``with_reference``."""
        m = self.config.n_mics
        if not with_reference:
            return rows[:m]
        if not self.has_reference:
            raise AudioError("with_reference: no audio.reference_channels are recorded (the speaker drive); "
                             "set them to the interface's loopback inputs")
        return rows[:m], rows[m:]

    def record(self, n_samples: int | None = None, *, settle_s: float | None = None,
               allow_overflow: bool = False, with_reference: bool = False):
        """The next ``n_samples`` microphone samples after ``settle_s`` from now.

        Returns
        -------
        (n_mics, n_samples) int16 or float32 (``config.dtype``)
            With ``with_reference=True``: ``(clip, reference)``, the reference ``(r, n_samples)`` being
            the speaker drive recorded in the same samples.

        Raises
        ------
        AudioOverflowError
            If an input overflow happened inside the window (unless ``allow_overflow``).
        """
        cfg = self.config
        n = cfg.clip_samples if n_samples is None else int(n_samples)
        if n < 1 or n > self.capacity:
            raise ValueError(f"n_samples: expected 1..{self.capacity}, got {n}")
        settle = cfg.settle_s if settle_s is None else settle_s
        with self._cond:
            start = self._total + int(round(settle * cfg.sr))
        self._wait_for(start + n, timeout_s=2.0 + 2.0 * (n / cfg.sr + settle))
        with self._cond:
            lost = [f for f in self._overflow_frames if start <= f <= start + n]
            clip = self._copy(start, n)
        if lost and not allow_overflow:
            raise AudioOverflowError(
                f"{len(lost)} input overflow(s) inside the recorded window of {n} samples; "
                "samples were lost (increase audio.latency or reduce the load)"
            )
        return self._split(clip, with_reference)

    def latest(self, n_samples: int, *, with_reference: bool = False) -> tuple:
        """The most recent ``n_samples`` (waiting until that many exist) and the frame count at their end.

        Returns
        -------
        clip : (n_mics, n_samples)
        reference : (r, n_samples), only with ``with_reference=True``
        end_frame : int
        """
        n = int(n_samples)
        if n < 1 or n > self.capacity:
            raise ValueError(f"n_samples: expected 1..{self.capacity}, got {n}")
        self._wait_for(n, timeout_s=2.0 + 2.0 * n / self.config.sr)
        with self._cond:
            end = self._total
            rows = self._copy(end - n, n)
        return (*self._split(rows, True), end) if with_reference else (self._split(rows, False), end)

    def read_since(self, frame: int, timeout_s: float = 2.0, *, with_reference: bool = False) -> tuple:
        """All samples from ``frame`` on (waiting for at least one); returns ``(clip, end_frame)``, or
        ``(clip, reference, end_frame)`` with ``with_reference=True``."""
        self._wait_for(frame + 1, timeout_s)
        with self._cond:
            end = self._total
            start = max(frame, end - self.capacity)
            rows = self._copy(start, end - start)
        return (*self._split(rows, True), end) if with_reference else (self._split(rows, False), end)

    def background(self, *, with_reference: bool = False):
        """The start-up background recording, ``background_s`` long: (n_mics, n_bg), or
        ``(background, background_reference (r, n_bg))`` with ``with_reference=True``."""
        return self.record(self.config.background_samples, with_reference=with_reference)

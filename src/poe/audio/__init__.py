"""Acoustic features of the POE finger's six microphones.

- :func:`average_spectrogram` / :func:`power_spectrogram`: time-averaged and framed
  one-sided power spectra (``scipy.signal.spectrogram`` conventions).
- :class:`FeatureConfig` + :class:`FeatureExtractor`: the paper's background-subtracted
  feature vector (504 values by default, see ``docs/audio.md``).
- :class:`StreamingFeatureExtractor`: the same features from a live stream at a fixed hop.

:class:`AudioFormat` (sample rate, microphones, clip and background lengths) is shared by the
twin, the robot and the features.

Audio arrays are ``(channels, samples)``, int16 (scaled by 1/32768) or float in [-1, 1].
Microphone index 0 is the paper's ``mic1`` (:data:`MIC_NAMES`).
"""

from .audio_format import AudioFormat
from .features import MIC_NAMES, FeatureConfig, FeatureExtractor, mic_index, mic_name
from .spectrogram import (
    average_spectrogram,
    band_bins,
    fft_frequencies,
    frame_count,
    get_window,
    power_spectrogram,
    power_to_db,
)
from .stream import StreamingFeatureExtractor
from .validation import INT16_FULL_SCALE, as_float_audio

__all__ = [
    "AudioFormat",
    "MIC_NAMES",
    "FeatureConfig",
    "FeatureExtractor",
    "StreamingFeatureExtractor",
    "average_spectrogram",
    "power_spectrogram",
    "power_to_db",
    "fft_frequencies",
    "band_bins",
    "frame_count",
    "get_window",
    "mic_name",
    "mic_index",
    "as_float_audio",
    "INT16_FULL_SCALE",
]

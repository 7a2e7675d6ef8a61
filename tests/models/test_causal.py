"""poe.models.causal: causal frame sequences and the sequence model over feature frames."""

from __future__ import annotations

import numpy as np
import pytest

from poe.models.causal import CausalKeypointModel, frame_sequences


def test_frame_sequences_are_causal_windows():
    X = np.arange(12.0).reshape(6, 2)
    S = frame_sequences(X, 3)
    for j in range(6):        # naive oracle: rows j-2..j, clamped at 0
        np.testing.assert_array_equal(S[j], X[[max(j - 2, 0), max(j - 1, 0), j]])
    with pytest.raises(ValueError, match=r"X: expected shape \(n, d\), got \(6,\)"):
        frame_sequences(np.zeros(6), 3)


def test_untrained_model_reads_only_the_newest_frame_and_training_uses_the_history():
    rng = np.random.default_rng(0)
    m = CausalKeypointModel(4, 1, 3, np.zeros((1, 3)), hidden=16)
    S = rng.normal(size=(5, 3, 4))
    T = S.copy()
    T[:, :2] = rng.normal(size=(5, 2, 4))          # other history, same newest frame
    np.testing.assert_allclose(m.predict(S), m.predict(T), atol=1e-6)
    # a target that needs the history (a difference of frames) is learnt with 3 frames, not with 1
    n = 1200
    X = np.cumsum(rng.normal(size=(n, 4)), axis=0) * 0.1
    Y = np.zeros((n, 1, 3))
    Y[1:, 0, 0] = np.diff(X[:, 0])
    vis = np.ones((1000, 1), bool)
    errs = []
    for k in (3, 1):
        cm = CausalKeypointModel(4, 1, k, np.zeros((1, 3)), hidden=16).fit(frame_sequences(X, k)[:1000], Y[:1000], vis,
                                                                          epochs=15, lr=3e-3)
        errs.append(np.abs(cm.predict(frame_sequences(X, k)[1000:])[:, 0, 0] - Y[1000:, 0, 0]).mean())
    assert errs[0] < 0.7 * errs[1], errs
    with pytest.raises(ValueError, match=r"seqs: expected shape \(N, 3, 4\), got \(2, 1, 4\)"):
        CausalKeypointModel(4, 1, 3, np.zeros((1, 3))).fit(np.zeros((2, 1, 4)), np.zeros((2, 1, 3)), np.ones((2, 1), bool))

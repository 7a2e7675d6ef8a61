"""A cached twin dataset is reused only when the twin code that made it is this code."""

from __future__ import annotations

import logging

from poe.data import PoeDataset
from poe.sim import simulate
from poe.sim.testing import tiny_config


def test_a_file_of_other_twin_code_is_simulated_again_with_the_same_content(tmp_path, monkeypatch, caplog):
    import poe.sim.generate as gen
    from poe.experiments.fingerprint import content_hash
    from poe.sim.source import twin_source_hash

    cfg = tiny_config(name="src", n_samples=6, trajectory={"samples_per_trajectory": 3}, camera={"n_points": 300})
    path = simulate(cfg, out_path=tmp_path / "a.h5", workers=1, progress=False)
    with PoeDataset(path) as ds:
        assert ds.attrs["twin_source"] == twin_source_hash() and len(twin_source_hash()) == 64
    made, digest = path.stat().st_mtime_ns, content_hash(path)
    assert simulate(cfg, out_path=path, workers=1, progress=False).stat().st_mtime_ns == made  # same code: reused

    import poe.sim.source as source

    for module in (gen, source):  # as if the twin's code had changed: what is written and what is compared
        monkeypatch.setattr(module, "twin_source_hash", lambda: "f" * 64)
    with caplog.at_level(logging.WARNING, logger="poe.sim.generate"):
        again = simulate(cfg, out_path=path, workers=1, progress=False)
    assert "was simulated by other twin code" in caplog.text
    assert again.stat().st_mtime_ns != made
    with PoeDataset(again) as ds:
        assert ds.attrs["twin_source"] == "f" * 64
    # What the file holds did not change, and the content hash says so (twin_source is left out of it).
    assert content_hash(again) == digest

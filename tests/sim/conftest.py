"""Session fixtures of the twin tests: the tiny twin dataset (built once) and a private mesh cache."""

from __future__ import annotations

import pytest

pytest.importorskip("gmsh")
pytest.importorskip("open3d")


@pytest.fixture(scope="session")
def tiny_dataset_path(tmp_path_factory):
    from poe.sim.testing import tiny_dataset

    return tiny_dataset(tmp_path_factory.mktemp("sim_tiny"))


@pytest.fixture(scope="session")
def tiny_config():
    from poe.sim.testing import tiny_config

    return tiny_config()

"""Every number of Table I, the contact table and the sensitivity map is what the code before the
task-registry refactor (issue 24) computed on the same data.

``golden/golden.json`` was written by ``golden/record.py``. Last recording (issue 24's re-record
after issue 22's twin): at 45448c7 (main after the sim and arap merges, before the train, feat and
exp merges) with issue 23's torch seeding of ``fit`` patched in, every number equals the code after
the refactor bit for bit; at f1a6fa1 (the sim branch alone, seeding patched in) Table I's POE-M rows
differ in the last digit (<= 3e-15 relative: the arap branch's per-frame Anderson dot products). The datasets are
remade here (the tiny twin, the contact test file, the two grid points) and must have the
recorded content hash (:func:`poe.experiments.fingerprint.content_hash`: the arrays, not the
file's bytes, which hold the writing time); when the twin itself changes (poe.sim), the test is skipped with the
reason, and record.py is rerun against the code before the next refactor.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import pytest
import yaml

from poe.cli import evaluate

HERE = Path(__file__).resolve().parent / "golden"
REPO = HERE.parents[2]
#: Paths in golden.json are written relative to the repository as ``{repo}/...``.
GOLDEN = json.loads((HERE / "golden.json").read_text().replace("{repo}/", f"{REPO.as_posix()}/"))
sys.path.insert(0, str(HERE))
from record import CONTACT, FAST  # noqa: E402


def _same(a, b, where="", rel=1e-9):
    """Recursive equality of JSON values, floats to ``rel`` (NaN equals NaN)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) <= set(b), f"{where}: keys {set(a) ^ set(b)}"
        for k in a:
            _same(a[k], b[k], f"{where}.{k}", rel)
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{where}: length"
        for i, (x, y) in enumerate(zip(a, b)):
            _same(x, y, f"{where}[{i}]", rel)
    elif isinstance(a, float) or isinstance(b, float):
        assert a is not None and b is not None, f"{where}: {a} vs {b}"
        assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=rel, abs=1e-12), f"{where}: {a} vs {b}"
    else:
        assert a == b, f"{where}: {a!r} vs {b!r}"


def _require_hash(path: Path, key: str) -> None:
    from poe.experiments.fingerprint import content_hash

    if content_hash(path) != GOLDEN["content_hashes"][key]:
        pytest.skip(f"{key} changed since golden.json was recorded (poe.sim or the fixture changed): rerun "
                    "tests/experiments/golden/record.py with the code before the next refactor")


@pytest.fixture(autouse=True)
def one_torch_thread():
    import torch

    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


@pytest.mark.slow  # six tiny trainings: about 60 s on the shared 2-core machine
def test_table1_numbers_unchanged(tmp_path):
    from poe.sim.testing import tiny_dataset

    data = Path(tiny_dataset(tmp_path / "sim", workers=1))
    _require_hash(data, "tiny.h5")
    ov = [f"data.path={data}", f"out_dir={tmp_path}", "table1.figure_samples=0", "table1.bootstrap_resamples=500",
          "table1.min_samples=1", "table1.train_overrides=[" + ", ".join(FAST) + "]"]
    assert evaluate.main(["--config", str(REPO / "configs/table1.yaml"), "--no-progress", *ov]) == 0
    res = json.loads((tmp_path / "table1" / "results.json").read_text())
    _same(GOLDEN["table1"]["per_sample"], res["per_sample"], "per_sample")
    _same(GOLDEN["table1"]["per_sample_floor"], res["per_sample_floor"], "floors")
    _same(GOLDEN["table1"]["claims"], [{k: c[k] for k in ("claim", "verdict", "difference", "ci95")}
                                       for c in res["claims"]], "claims")


@pytest.mark.slow  # four small trainings and 40 bootstrap resamples
def test_contact_table_numbers_unchanged(tmp_path):
    sys.path.insert(0, str(REPO / "tests"))
    from contact.test_estimator import make_contact_dataset

    make_contact_dataset(tmp_path / "contact.h5", n=120)
    _require_hash(tmp_path / "contact.h5", "contact.h5")
    assert evaluate.main(["--config", str(REPO / "configs/contact_table.yaml"), "--no-progress",
                          f"data.path={tmp_path / 'contact.h5'}", f"out_dir={tmp_path}", "name=ct", *CONTACT]) == 0
    res = json.loads((tmp_path / "ct" / "results.json").read_text())
    for r in res["rows"].values():
        r.pop("fit", None)
    _same(GOLDEN["contact_table"], {k: res[k] for k in ("rows", "ablation", "paired", "reference")}, "contact")


@pytest.mark.slow  # two tiny twins and four KNN tables
def test_sensitivity_numbers_unchanged(tmp_path, monkeypatch):
    pytest.importorskip("gmsh")
    cfg = GOLDEN["sensitivity"]["config"]
    cfg["out_dir"] = str(tmp_path / "runs")
    cfg["table1"]["min_samples"] = 1
    (tmp_path / "sens.yaml").write_text(yaml.safe_dump(cfg))
    monkeypatch.chdir(tmp_path)
    assert evaluate.main(["--config", str(tmp_path / "sens.yaml"), "--no-progress"]) == 0
    res = json.loads((tmp_path / "runs" / "twin_sensitivity" / "results.json").read_text())
    for k, p in enumerate(res["points"]):
        _require_hash(tmp_path / p["dataset"], f"sens_point{k}.h5")
    _same(GOLDEN["sensitivity"]["points"], [{k: p[k] for k in ("settings", "rows", "claims")} for p in res["points"]],
          "points")

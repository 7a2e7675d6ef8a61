"""Record the golden numbers of Table I, the contact table and the sensitivity map (issue 24).

Run once with the code *before* a refactor, from the repository root of a checkout of that code
(e.g. ``git worktree add ../old <commit>``, copy this file there)::

    PYTHONPATH=$PWD/src python tests/experiments/golden/record.py tests/experiments/golden

It writes ``golden.json`` and the datasets the numbers come from (``tiny.h5``, ``contact.h5``,
``sens_point*.h5``: not committed; the test remakes them and checks their content hash);
``tests/experiments/test_golden.py`` recomputes every number with the current code. Every task runs
through ``poe-eval`` (``poe.cli.evaluate.main``), which both the code before and after the task
registry (issue 24) dispatch, so the same file records with either.
"""

from __future__ import annotations

import json
import shutil
import sys
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[3]
FAST = ["train.epochs=2", "train.max_minutes=0", "deepsoro.prototype_points=128", "deepsoro.target_points=128",
        "poem.eval_anchors=2", "poem.anchor_iters=10", "poem.max_iters=5", "poem.surface_points=1000",
        "train.progress=false"]
CONTACT = ["contact_table.n_bootstrap=40", "contact_table.ablation=[MLP (poe)]", "contact_table.contrast=false",
           "contact_table.figure=false", "contact_table.rows=[{label: SVM (baseline), overrides: [method=svm]}, "
           "{label: MLP (poe), overrides: [method=mlp]}]",
           "contact_table.train_overrides=[train.epochs=4, train.lr=3e-3]"]


def table1_numbers(res: dict) -> dict:
    return {"per_sample": res["per_sample"], "per_sample_floor": res["per_sample_floor"],
            "claims": [{k: c[k] for k in ("claim", "verdict", "difference", "ci95")} for c in res["claims"]]}


def main(dest: Path) -> None:
    import torch

    torch.set_num_threads(1)
    sys.path.insert(0, str(REPO / "tests"))
    try:
        from contact.test_estimator import make_contact_dataset
    except ImportError:  # before issue 24 the contact tests lived in tests/models/
        from models.test_contact import make_contact_dataset

    from poe.sim.testing import tiny_dataset

    dest.mkdir(parents=True, exist_ok=True)
    work = dest / "_work"
    shutil.rmtree(work, ignore_errors=True)
    tiny = Path(tiny_dataset(work / "sim", workers=1))
    shutil.copy(tiny, dest / "tiny.h5")
    golden = {}
    from poe.cli import evaluate

    ov = [f"data.path={dest / 'tiny.h5'}", f"out_dir={work}", "table1.figure_samples=0",
          "table1.bootstrap_resamples=500", *_min_samples("table1."), *_one_process("table1."),
          "table1.train_overrides=[" + ", ".join(FAST) + "]"]
    assert evaluate.main(["--config", str(REPO / "configs/table1.yaml"), "--no-progress", *ov]) == 0
    golden["table1"] = table1_numbers(json.loads((work / "table1" / "results.json").read_text()))
    make_contact_dataset(dest / "contact.h5", n=120)
    assert evaluate.main(["--config", str(REPO / "configs/contact_table.yaml"), "--no-progress",
                          f"data.path={dest / 'contact.h5'}", f"out_dir={work}", "name=ct", *CONTACT]) == 0
    res = json.loads((work / "ct" / "results.json").read_text())
    golden["contact_table"] = {k: res[k] for k in ("rows", "ablation", "paired", "reference")}
    for r in golden["contact_table"]["rows"].values():
        r.pop("fit", None)
    golden["sensitivity"] = sensitivity(dest, work)
    # content hashes of the four files: poe.experiments.fingerprint.content_hash (added by the refactor;
    # with older code, compute them afterwards with the newer function on the files left in dest/)
    try:
        from poe.experiments.fingerprint import content_hash

        golden["content_hashes"] = {k: content_hash(dest / k) for k in
                                    ("tiny.h5", "contact.h5", "sens_point0.h5", "sens_point1.h5")}
    except ImportError:
        pass
    # paths relative to the repository (test_golden.py substitutes its own checkout for {repo})
    (dest / "golden.json").write_text(json.dumps(golden, indent=1).replace(f"{REPO.as_posix()}/", "{repo}/"))
    shutil.rmtree(work, ignore_errors=True)


def _min_samples(prefix: str) -> list[str]:
    """``[prefix + "min_samples=1"]`` where Table I has the small-sample rule (issue 23), else ``[]``:
    with one sample enough, a verdict is what the code before the rule printed."""
    from dataclasses import fields

    from poe.experiments import config

    section = getattr(config, "Table1Config", None)
    return [f"{prefix}min_samples=1"] if section and "min_samples" in {f.name for f in fields(section)} else []


def _one_process(prefix: str) -> list[str]:
    """``[prefix + "workers=1"]`` where Table I can score rows in worker processes: the recording has
    every row in turn in one process (the test runs the shipped config's workers against it)."""
    from dataclasses import fields

    from poe.experiments import config

    return [f"{prefix}workers=1"] if "workers" in {f.name for f in fields(config.Table1Config)} else []


def sensitivity(dest: Path, work: Path) -> dict:
    """The 2-point grid of tests/experiments/test_sensitivity.py; its point datasets are copied."""
    import os

    import yaml

    from poe.cli import evaluate

    cfg = yaml.safe_load((REPO / "configs/twin_sensitivity.yaml").read_text())
    cfg["out_dir"] = "runs"  # relative to the working folder (the test sets its own)
    cfg["data"] = {"sim_config": str(REPO / "configs/sim/tiny.yaml"), "workers": 1,
                   "sim_overrides": ["n_samples=16", "trajectory.samples_per_trajectory=8", "camera.n_points=300",
                                     "contact.episode_probability=1.0"]}
    cfg["sensitivity"].update(design="full", backend="process", workers=1,
                              factors=[{"key": "acoustics.nuisance_scale", "label": "nuisance", "levels": [0.0, 2.0]}])
    cfg["table1"]["rows"] = [{**r, "config": str(REPO / r["config"])} for r in cfg["table1"]["rows"][:2]]
    cfg["table1"].update(bootstrap_resamples=200, floors=False)
    (work / "sens.yaml").write_text(yaml.safe_dump({**cfg, "table1": {**cfg["table1"], **(
        {"min_samples": 1} if _min_samples("") else {})}}))
    old = os.getcwd()
    os.chdir(work)
    try:
        assert evaluate.main(["--config", str(work / "sens.yaml"), "--no-progress"]) == 0
    finally:
        os.chdir(old)
    res = json.loads((work / "runs" / "twin_sensitivity" / "results.json").read_text())
    out = []
    for k, p in enumerate(res["points"]):
        shutil.copy(work / p["dataset"], dest / f"sens_point{k}.h5")
        out.append({"settings": p["settings"], "rows": p["rows"], "claims": p["claims"]})
    return {"config": cfg, "points": out}


if __name__ == "__main__":
    main(Path(sys.argv[1]))

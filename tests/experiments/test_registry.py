"""The task registry: every task dispatches through poe-eval with the same flags and errors;
the docs' example task registers and runs; poe-eval --list / --run; "not enough data"."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import numpy as np
import pytest

from poe.cli import evaluate
from poe.experiments import registry

REPO = Path(__file__).resolve().parents[2]
TASKS = ["table1", "arap_study", "table1_seeds", "beyond", "contact_table", "twin_sensitivity", "high_rate",
         "gripper_table", "transfer"]
CONFIG = {"table1_seeds": "table1_seeds", "twin_sensitivity": "twin_sensitivity"}


@pytest.fixture
def synthetic(tmp_path, finger):
    from tests.conftest import make_synthetic_dataset

    path = tmp_path / "syn.h5"
    make_synthetic_dataset(path, finger, n=12)
    return path


def test_list_and_help_name_every_task_from_the_registry(capsys):
    assert evaluate.main(["--list"]) == 0
    listed = capsys.readouterr().out
    assert sorted(re.findall(r"^  (\w+) ", listed, re.M)) == sorted(TASKS)
    with pytest.raises(SystemExit):
        evaluate.main(["--help"])
    helped = capsys.readouterr().out
    assert all(t in helped for t in TASKS) and "--run" in helped


@pytest.mark.parametrize("name", TASKS)
def test_each_task_dispatches_with_the_same_flags(name, synthetic, tmp_path, monkeypatch, capsys):
    task = registry.get_task(name)
    calls = []

    def fake_run(cfg, ds, out_dir, progress):
        calls.append((cfg, None if ds is None else Path(ds.path), out_dir, progress))
        (out_dir / "table.md").write_text(f"| {name} |\n")
        (out_dir / "results.json").write_text("{}")
        return {"task": name}

    monkeypatch.setitem(registry._TASKS, name, dataclasses.replace(task, run=fake_run, check=None))
    data = [] if not task.opens_dataset else [f"data.path={synthetic}"]
    args = ["--config", str(REPO / "configs" / f"{name}.yaml"), "-v", "--no-progress", f"out_dir={tmp_path / 'r'}",
            "name=x", *data]
    assert evaluate.main(args) == 0
    (cfg, ds_path, out, progress), = calls
    assert type(cfg) is registry.config_class(name) and cfg.task == name and cfg.name == "x"
    assert set(task.sections) <= {f.name for f in dataclasses.fields(cfg)}
    assert progress is False and out == tmp_path / "r" / "x" and (out / "config.yaml").is_file()
    assert ds_path == (synthetic if task.opens_dataset else None)
    printed = capsys.readouterr().out
    line = "Made from dataset content sha256" if task.opens_dataset else "Made from datasets named in results.json"
    assert f"| {name} |" in printed and line in printed     # the runner's fingerprint line
    res = json.loads((out / "results.json").read_text())
    assert res["fingerprint"]["environment"]["numpy"] == np.__version__
    # the same one-line error and exit status 2 for an unknown key of the task's first section
    section = next(iter(task.sections))
    assert evaluate.main([*args, f"{section}.no_such_key=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("poe-eval: error: ") and "no_such_key" in err[0]


def test_unknown_task_and_missing_dataset_are_one_line_errors(tmp_path, capsys):
    assert evaluate.main(["--config", str(REPO / "configs/table1.yaml"), "task=nope"]) == 2
    assert "task: expected one of" in capsys.readouterr().err
    assert evaluate.main(["--config", str(REPO / "configs/beyond.yaml"), f"data.path={tmp_path / 'no.h5'}",
                          f"out_dir={tmp_path}"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "dataset not found" in err[0] and not (tmp_path / "beyond").exists()


def test_the_docs_example_task_registers_and_runs(synthetic, tmp_path, monkeypatch, capsys):
    text = (REPO / "docs/experiments.md").read_text()
    code = re.findall(r"```python\n(.*?)```", text, re.S)
    module = next(c for c in code if "register(Task(" in c)
    assert 20 <= len(module.strip().splitlines()) <= 40
    monkeypatch.setattr(registry, "_TASKS", dict(registry._TASKS))
    import sys
    import types

    mod = types.ModuleType("example_task")
    monkeypatch.setitem(sys.modules, "example_task", mod)
    exec(compile(module, "docs/experiments.md", "exec"), mod.__dict__)
    cfg = tmp_path / "row_count.yaml"
    cfg.write_text(f"task: row_count\nname: rc\nout_dir: {tmp_path}\ndata: {{path: {synthetic}}}\n"
                   "row_count: {min_samples: 4}\n")
    assert evaluate.main(["--config", str(cfg), "--no-progress"]) == 0
    res = json.loads((tmp_path / "rc" / "results.json").read_text())
    assert res["trajectories"] == [0, 1, 2] and res["samples"] == [4, 4, 4]      # 12 samples, 4 per trajectory
    assert evaluate.main(["--list"]) == 0 and "row_count" in capsys.readouterr().out


def test_expected_content_hash_mismatch_warns_once(synthetic, tmp_path, monkeypatch, caplog):
    task = registry.get_task("beyond")
    monkeypatch.setitem(registry._TASKS, "beyond", dataclasses.replace(
        task, run=lambda cfg, ds, out, progress: {}))
    from poe.experiments import load_experiment, run

    cfg = load_experiment(REPO / "configs/beyond.yaml", [f"data.path={synthetic}", f"out_dir={tmp_path}",
                                                         "data.expected_content_hash=abc123"])
    with caplog.at_level("WARNING"):
        run(cfg, progress=False)
    warned = [r for r in caplog.records if r.levelname == "WARNING"]
    assert len(warned) == 1 and "will not match the README's" in warned[0].getMessage()


def test_claims_need_enough_samples():
    from poe.experiments.claims import check_claims, enough_samples
    from poe.experiments.config import ClaimSpec

    rng = np.random.default_rng(0)
    specs = [ClaimSpec("lower_mean", "A", "B"), ClaimSpec("lower_worst5", "A", "B"),
             ClaimSpec("higher_mean_with_contact", "B")]

    def verdicts(n, min_samples):
        a = rng.gamma(2, 1, n)
        per = {"A": a, "B": a + 5.0}                          # B is worse on every sample
        contact = np.arange(n) % 2 == 0
        per["B"] = np.where(contact, per["B"] + 5.0, per["B"])
        return [c["verdict"] for c in check_claims(per, contact, n_resamples=300, specs=specs,
                                                   min_samples=min_samples)]

    assert verdicts(12, 20) == ["not enough data"] * 3        # a 12-sample split: one sample in the tail
    assert verdicts(12, 1) == ["holds"] * 3
    assert verdicts(100, 20) == ["holds", "not enough data", "holds"]   # 5 samples in the tail
    assert verdicts(400, 20) == ["holds"] * 3
    assert not enough_samples(380, "worst5_mean", 20) and enough_samples(381, "worst5_mean", 20)
    assert enough_samples(20, "mean", 20) and not enough_samples(19, "mean", 20)


def test_claim_specs_name_rows():
    from poe.experiments.config import ClaimSpec, Table1Config

    with pytest.raises(ValueError, match=r"not row labels"):
        Table1Config(claims=[ClaimSpec("lower_mean", "POE-M", "nope")])
    with pytest.raises(ValueError, match="expected one of"):
        ClaimSpec("lower_median", "a", "b")


def test_score_one_run_without_retraining(tmp_path, synthetic, capsys, caplog):
    from poe.cli.train import main as train

    with caplog.at_level("INFO", logger="poe.cli.train"):
        assert train(["--config", str(REPO / "configs/position_knn.yaml"), "--data", str(synthetic),
                      "--out", str(tmp_path), "--no-progress"]) == 0
    assert "not a held-out score: the validation samples are in the lookup table" in caplog.text
    run_dir = tmp_path / "position_knn"
    before = sorted(p.name for p in run_dir.iterdir())
    assert evaluate.main(["--run", str(run_dir), "--no-progress"]) == 0
    out = run_dir / "score-syn"
    res = json.loads((out / "results.json").read_text())
    row = res["rows"][0]
    per = np.asarray(res["per_sample"]["position_knn"])
    from poe.data import PoeDataset

    with PoeDataset(synthetic) as ds:
        assert res["test_indices"] == ds.split["test"].tolist() and len(per) == res["n_test"]
    assert row["mean"] == pytest.approx(per.mean()) and row["max"] == pytest.approx(per.max())
    assert row["worst5_mean"] == pytest.approx(np.sort(per)[-1])      # ceil(0.05 n) = 1 of the few samples
    assert "floor_mean" in row and (out / "boxplot.png").stat().st_size > 1000   # no floor: no twin camera
    assert "| position_knn |" in capsys.readouterr().out and "dataset content sha256" in (out / "table.md").read_text()
    assert sorted(p.name for p in run_dir.iterdir() if p.name != "score-syn") == before   # nothing retrained
    assert evaluate.main(["--run", str(tmp_path / "nothing")]) == 2


def test_fingerprint_line_names_the_dataset_or_says_there_is_none():
    from poe.experiments.fingerprint import fingerprint, fingerprint_markdown

    assert fingerprint_markdown(fingerprint("ab12")).startswith("Made from dataset content sha256 `ab12` with poe ")
    line = fingerprint_markdown(fingerprint(None))     # tasks over several datasets (gripper, sensitivity)
    assert line.startswith("Made from datasets named in results.json (no one dataset) with poe ")

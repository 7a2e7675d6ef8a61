from dataclasses import dataclass, field
from typing import Literal, Optional

import pytest
import yaml

from poe.config import (apply_overrides, config_from_dict, config_hash, config_to_dict, load_config,
                        parse_overrides, save_config)


@dataclass
class Train:
    lr: float = 1e-3
    epochs: int = 10
    device: Literal["cpu", "cuda", "auto"] = "auto"
    mics: Optional[tuple[int, ...]] = None

    def __post_init__(self):
        if self.lr <= 0:
            raise ValueError(f"train.lr must be > 0, got {self.lr}")


@dataclass
class Run:
    name: str = "run"
    seed: int = 0
    train: Train = field(default_factory=Train)
    tags: list[str] = field(default_factory=list)


def test_parse_overrides_types():
    parsed = parse_overrides(["train.lr=3e-4", "train.epochs=5", "name=abc", "flag=true", "x=null", "l=[1, 2]"])
    assert parsed == [(["train", "lr"], 3e-4), (["train", "epochs"], 5), (["name"], "abc"), (["flag"], True),
                      (["x"], None), (["l"], [1, 2])]
    assert isinstance(parsed[0][1], float)


@pytest.mark.parametrize("bad", ["train.lr", "=3", "a..b=1"])
def test_parse_overrides_errors(bad):
    with pytest.raises(ValueError, match="override"):
        parse_overrides([bad])


def test_load_yaml_with_overrides(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump({"name": "x", "train": {"lr": 0.01, "mics": [1, 2, 3, 4, 5]}}))
    cfg = load_config(Run, p, ["train.epochs=3", "train.lr=3e-4", "tags=[a, b]"])
    assert cfg == Run(name="x", train=Train(lr=3e-4, epochs=3, mics=(1, 2, 3, 4, 5)), tags=["a", "b"])
    out = save_config(cfg, tmp_path / "out" / "config.yaml")
    assert load_config(Run, out) == cfg
    assert config_to_dict(cfg)["train"]["mics"] == [1, 2, 3, 4, 5]


@pytest.mark.parametrize("overrides, match", [
    (["train.lrr=1"], r"unknown key 'train.lrr'; allowed keys of 'train': device, epochs, lr, mics"),
    (["nme=1"], r"unknown key 'nme'; allowed keys at the top level: name, seed, tags, train"),
    (["train.epochs=1.5"], r"'train.epochs': expected int, got 1.5"),
    (["train.epochs=true"], r"'train.epochs': expected int, got True"),
    (["seed=abc"], r"'seed': expected int, got 'abc'"),
    (["train.device=tpu"], r"'train.device': expected one of \['cpu', 'cuda', 'auto'\], got 'tpu'"),
    (["train=3"], r"'train': expected a mapping for Train"),
    (["train.lr=-1"], r"train.lr must be > 0"),
    (["train.mics=[1, x]"], r"'train.mics'"),
])
def test_errors_name_the_key(overrides, match):
    with pytest.raises(ValueError, match=match):
        load_config(Run, None, overrides)


def test_missing_file_and_bad_yaml(tmp_path):
    with pytest.raises(OSError, match="config file not found"):
        load_config(Run, tmp_path / "missing.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(ValueError, match="not valid YAML"):
        load_config(Run, bad)
    lst = tmp_path / "list.yaml"
    lst.write_text("- 1\n- 2\n")
    with pytest.raises(ValueError, match="expected a mapping at the top level"):
        load_config(Run, lst)


def test_apply_overrides_does_not_mutate_and_hash_is_stable():
    base = {"train": {"lr": 1.0}}
    out = apply_overrides(base, ["train.lr=2", "new.key=3"])
    assert base == {"train": {"lr": 1.0}} and out == {"train": {"lr": 2}, "new": {"key": 3}}
    assert config_hash(Run()) == config_hash(Run())
    assert config_hash(Run()) != config_hash(Run(seed=1))
    assert config_from_dict(Run, {"train": {"lr": 2}}).train.lr == 2.0


def test_peek_key_reads_one_top_level_key(tmp_path):
    from poe.config import peek_key

    path = tmp_path / "c.yaml"
    path.write_text("task: contact_table\nname: x\n")
    assert peek_key(path, "task") == "contact_table" and peek_key(path, "model") is None
    assert peek_key(tmp_path / "missing.yaml", "task") is None
    (tmp_path / "list.yaml").write_text("- 1\n- 2\n")
    assert peek_key(tmp_path / "list.yaml", "task") is None


def test_renamed_module_attributes_warn_and_resolve():
    """poe.config.renamed_attribute behind the four modules' __getattr__: the new class, a
    DeprecationWarning naming both (attributed to the caller), AttributeError for other names."""
    import warnings

    import poe.hardware
    import poe.hardware.config as hc
    import poe.sim
    import poe.sim.config as sc
    from poe.config import renamed_attribute

    cases = [(poe.sim, "ServoConfig", sc.TwinServoConfig,
              "poe.sim.ServoConfig is deprecated; use poe.sim.TwinServoConfig (the twin's class, not the hardware's)"),
             (sc, "ContactConfig", sc.TwinContactConfig,
              "poe.sim.config.ContactConfig is deprecated; use TwinContactConfig (the twin's class, not the hardware's)"),
             (poe.hardware, "CameraConfig", hc.RGBDCameraConfig,
              "poe.hardware.CameraConfig is deprecated (poe.sim has its own CameraConfig); use "
              "poe.hardware.RGBDCameraConfig"),
             (hc, "TrajectoryConfig", hc.CollectTrajectoryConfig,
              "poe.hardware.config.TrajectoryConfig is deprecated (poe.sim has its own TrajectoryConfig); use "
              "CollectTrajectoryConfig")]
    for module, old, cls, message in cases:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            assert getattr(module, old) is cls
        assert [str(w.message) for w in caught] == [message]
        assert caught[0].category is DeprecationWarning and caught[0].filename == __file__
        with pytest.raises(AttributeError, match=f"module '{module.__name__}' has no attribute 'Nope'"):
            getattr(module, "Nope")
    with pytest.raises(AttributeError, match="module 'm' has no attribute 'b'"):
        renamed_attribute("m", "b", {"a": "A"}, lambda new: new, "{module}.{name} -> {new}")

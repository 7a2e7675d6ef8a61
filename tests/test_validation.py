"""The per-field checks of :mod:`poe.validation` (``number`` / ``integer`` / ``choice`` / ``checked`` and
``check_fields``), and the messages of the configs that declare their checks with them (the same as
the ``check_*`` calls they replaced in ``__post_init__``)."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import pytest

from poe.config import config_hash, config_to_dict
from poe.validation import CHECK, check_fields, checked, choice, integer, number


@dataclass
class _Checked:
    rate: float = number(2.0)
    settle: float = number(0.0, strict=False)
    fraction: float = number(0.5, strict=False, maximum=1.0, maximum_strict=True)
    count: int = integer(3)
    seed: int = integer(0, minimum=0)
    mode: str = choice("a", ("a", "b"))
    free: float = -7.0

    def __post_init__(self) -> None:
        check_fields(self, "sec")


@dataclass
class _Plain:
    rate: float = 2.0
    settle: float = 0.0
    fraction: float = 0.5
    count: int = 3
    seed: int = 0
    mode: str = "a"
    free: float = -7.0


@pytest.mark.parametrize("kwargs, exc, message", [
    ({"rate": 0.0}, ValueError, "sec.rate: expected a number > 0, got 0.0"),
    ({"rate": "2"}, TypeError, "sec.rate: expected a number, got str '2'"),
    ({"rate": True}, TypeError, "sec.rate: expected a number, got bool True"),
    ({"rate": math.inf}, ValueError, "sec.rate: expected a finite number, got inf"),
    ({"settle": -0.5}, ValueError, "sec.settle: expected a number >= 0, got -0.5"),
    ({"fraction": 1.0}, ValueError, "sec.fraction: expected a number >= 0 and < 1, got 1.0"),
    ({"count": 0}, ValueError, "sec.count: expected an int >= 1, got 0"),
    ({"count": 2.0}, TypeError, "sec.count: expected an int, got float 2.0"),
    ({"seed": -1}, ValueError, "sec.seed: expected an int >= 0, got -1"),
    ({"mode": "c"}, ValueError, "sec.mode: expected one of 'a', 'b', got 'c'"),
])
def test_each_rule_raises_its_error_with_the_dotted_name(kwargs, exc, message):
    with pytest.raises(exc) as info:
        _Checked(**kwargs)
    assert str(info.value) == message


def test_valid_values_pass_and_are_kept_as_given():
    c = _Checked(rate=1, settle=0.0, fraction=0.0, count=1, seed=0, mode="b", free=math.nan)
    assert (c.rate, c.settle, c.fraction, c.count, c.seed, c.mode) == (1, 0.0, 0.0, 1, 0, "b")
    assert type(c.rate) is int                      # checked, not converted
    assert math.isnan(c.free)                       # a field without a check is not looked at


def test_rules_agree_with_a_naive_predicate():
    # oracle: the bounds written out by hand, over a grid of values
    for v in (-1.0, -1e-12, 0.0, 1e-12, 0.5, 1.0 - 1e-12, 1.0, 2.0):
        for name, ok in (("rate", v > 0), ("settle", v >= 0), ("fraction", 0 <= v < 1)):
            if ok:
                _Checked(**{name: v})
            else:
                with pytest.raises(ValueError, match=rf"^sec\.{name}: "):
                    _Checked(**{name: v})


def test_fields_are_checked_in_field_order():
    with pytest.raises(ValueError, match=r"^sec\.rate: "):
        _Checked(rate=-1.0, count=0, mode="z")
    with pytest.raises(ValueError, match=r"^sec\.count: "):
        _Checked(count=0, mode="z")


def test_checked_calls_a_custom_rule_with_the_prefixed_name():
    seen = []

    @dataclass
    class C:
        x: float = checked(4.0, lambda name, value: seen.append((name, value)))

        def __post_init__(self) -> None:
            check_fields(self, "outer.inner")

    C(x=5.0)
    assert seen == [("outer.inner.x", 5.0)]
    with pytest.raises(TypeError, match=r"^check: expected a callable \(name, value\), got 3"):
        checked(1.0, 3)


def test_a_checked_field_is_a_plain_field_for_defaults_dicts_and_hashes():
    assert [f.name for f in fields(_Checked)] == [f.name for f in fields(_Plain)]
    assert [f.default for f in fields(_Checked)] == [f.default for f in fields(_Plain)]
    assert _Checked.rate == 2.0                      # the class attribute holds the default
    assert all(CHECK in f.metadata for f in fields(_Checked) if f.name != "free")
    assert config_to_dict(_Checked()) == config_to_dict(_Plain())
    assert config_hash(_Checked(count=5)) == config_hash(_Plain(count=5))


# The configs that declare their checks per field: the messages of the checks they replaced.
def _configs():
    from poe.finger.config import FingerConfig
    from poe.hardware.config import CollectTrajectoryConfig, HSVRange, PointCloudConfig, RGBDCameraConfig
    from poe.models.config import POEMConfig
    from poe.sim.crosstalk import CrossTalkConfig

    return [
        (lambda: RGBDCameraConfig(timeout_s=0), ValueError, "camera.timeout_s: expected a number > 0, got 0"),
        (lambda: RGBDCameraConfig(settle_s=-1.0), ValueError, "camera.settle_s: expected a number >= 0, got -1.0"),
        (lambda: CollectTrajectoryConfig(seed=-1), ValueError, "trajectory.seed: expected an int >= 0, got -1"),
        (lambda: CollectTrajectoryConfig(samples=1.5), TypeError, "trajectory.samples: expected an int, got float 1.5"),
        (lambda: HSVRange(s_min=-0.1), ValueError, "hsv.s_min: expected a number >= 0, got -0.1"),
        (lambda: PointCloudConfig(marker_center="mean"), ValueError,
         "pointcloud.marker_center: expected one of 'centroid', 'enclosing', got 'mean'"),
        (lambda: PointCloudConfig(marker_min_extent=1.5), ValueError,
         "pointcloud.marker_min_extent: expected a number >= 0 and <= 1, got 1.5"),
        (lambda: PointCloudConfig(scale_to_mm=0.0), ValueError, "pointcloud.scale_to_mm: expected a number > 0, got 0.0"),
        (lambda: POEMConfig(mic_dropout=1.0), ValueError, "poem.mic_dropout: expected a number >= 0 and < 1, got 1.0"),
        (lambda: POEMConfig(dead_mic_db=0.0), ValueError, "poem.dead_mic_db: expected a number < 0, got 0.0"),
        (lambda: POEMConfig(cloud_epochs=-1), ValueError, "poem.cloud_epochs: expected an int >= 0, got -1"),
        (lambda: POEMConfig(eval_anchors=0), ValueError, "poem.eval_anchors: expected an int >= 1, got 0"),
        (lambda: POEMConfig(lam=-1e-3), ValueError, "poem.lam: expected a number >= 0, got -0.001"),
        (lambda: POEMConfig(supervision="clouds"), ValueError,
         "poem.supervision: expected one of 'markers', 'e2e', 'markerless', got 'clouds'"),
        (lambda: FingerConfig(cavity_depth=0.0), ValueError, "FingerConfig.cavity_depth must be > 0, got 0.0"),
        (lambda: FingerConfig(edge_length=-2), ValueError, "FingerConfig.edge_length must be > 0, got -2"),
        (lambda: CrossTalkConfig(palm_speed=0), ValueError, "CrossTalkConfig.palm_speed: expected a number > 0, got 0"),
        (lambda: CrossTalkConfig(airborne_level=-1.0), ValueError,
         "CrossTalkConfig.airborne_level: expected a number >= 0, got -1.0"),
    ]


@pytest.mark.parametrize("build, exc, message", _configs(), ids=lambda v: v.split(":")[0].split(" ")[0]
                         if isinstance(v, str) else "")
def test_converted_configs_keep_their_messages(build, exc, message):
    with pytest.raises(exc) as info:
        build()
    assert str(info.value) == message

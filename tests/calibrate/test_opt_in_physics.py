"""The twin's opt-in fields for calibration and the stand-ins: defaults unchanged, physics as stated."""

from __future__ import annotations

import numpy as np
import pytest

from poe.config import config_hash, config_to_dict, load_config
from poe.sim.config import AcousticsConfig, FemConfig, SimConfig, TwinServoConfig

#: config_hash(SimConfig()) before the opt-in fields existed (main at 4071e87): must not move
DEFAULT_HASH = "f946b97e43bc"


def test_opt_in_fields_leave_default_dict_and_hash():
    d = config_to_dict(SimConfig())
    for section, name in (("servo", "tendon_offsets"), ("fem", "tip_stiffness_factor"), ("fem", "tip_stiff_length"),
                          ("acoustics", "mic_gain_db"), ("acoustics", "mic_ripple_db"),
                          ("acoustics", "mic_height_offset")):
        assert name not in d[section]
    assert config_hash(SimConfig()) == DEFAULT_HASH


def test_stated_fields_round_trip_through_yaml(tmp_path):
    import yaml

    cfg = SimConfig(servo=TwinServoConfig(tendon_offsets=(-0.5, 0.1, -0.2, 0.0)),
                    acoustics=AcousticsConfig(mic_gain_db=(1.0,) * 6, mic_ripple_db=((0.1,) * 6,) * 6))
    p = tmp_path / "c.yaml"
    p.write_text(yaml.safe_dump(config_to_dict(cfg)))
    back = load_config(SimConfig, p)
    assert back.servo.tendon_offsets == (-0.5, 0.1, -0.2, 0.0)
    assert back.acoustics.mic_ripple_db == ((0.1,) * 6,) * 6
    assert config_hash(back) == config_hash(cfg) != DEFAULT_HASH


def test_optional_tuple_validation():
    with pytest.raises(ValueError, match=r"AcousticsConfig.mic_ripple_db: expected rows of 6 values, got 2"):
        AcousticsConfig(mic_ripple_db=((0.0, 0.0),) * 6)
    with pytest.raises(ValueError, match=r"TwinServoConfig.tendon_offsets: expected finite values"):
        TwinServoConfig(tendon_offsets=(float("nan"), 0.0, 0.0, 0.0))


def test_tendon_offsets_replace_the_draw():
    from poe.sim.twin import tendon_preload

    assert np.array_equal(tendon_preload(SimConfig(servo=TwinServoConfig(tendon_offsets=(0.1, 0.2, 0.3, 0.4)))),
                          [0.1, 0.2, 0.3, 0.4])
    with pytest.raises(ValueError, match=r"tendon_offsets: expected 4 values \(one per tendon\), got 2"):
        tendon_preload(SimConfig(servo=TwinServoConfig(tendon_offsets=(0.1, 0.2))))


def test_per_element_modulus_scales_energy_and_forces():
    from poe.sim.fem import ElasticBody

    rng = np.random.default_rng(0)
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]], float)
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    tets[1] = tets[1] if np.linalg.det((nodes[tets[1][1:]] - nodes[tets[1][0]]).T) > 0 else tets[1][[0, 2, 1, 3]]
    x = nodes + 0.05 * rng.standard_normal(nodes.shape)
    one = ElasticBody(nodes, tets, 0.5, 0.45)
    same = ElasticBody(nodes, tets, np.array([0.5, 0.5]), 0.45)
    g1, H1 = one.gradient_hessian(x)
    g2, H2 = same.gradient_hessian(x)
    assert np.allclose(g1, g2, rtol=1e-13, atol=0) and np.allclose(H1.toarray(), H2.toarray(), rtol=1e-13, atol=0)
    # energy is linear in E (mu and lambda both are): doubling one element's E adds its energy once more
    e_one = [ElasticBody(nodes, tets[[k]], 0.5, 0.45).energy(x) for k in range(2)]
    assert ElasticBody(nodes, tets, np.array([1.0, 0.5]), 0.45).energy(x) == pytest.approx(2 * e_one[0] + e_one[1])
    with pytest.raises(ValueError, match=r"youngs_modulus: expected a float or shape \(2,\), got shape \(3,\)"):
        ElasticBody(nodes, tets, np.ones(3), 0.45)


def test_stiffer_tip_only_in_the_tip():
    from poe.sim.twin import element_moduli

    cfg = SimConfig(fem=FemConfig(tip_stiffness_factor=3.0, tip_stiff_length=15.0))
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0, 0, 100], [1, 0, 100], [0, 1, 100], [0, 0, 101]],
                     float)
    E = element_moduli(cfg, nodes, np.array([[0, 1, 2, 3], [4, 5, 6, 7]]), length=110.0)
    assert E == pytest.approx([0.5 * 0.75, 3 * 0.5 * 0.75])
    assert element_moduli(SimConfig(), nodes, np.array([[0, 1, 2, 3]]), 110.0) == 0.5 * 0.75


def test_stated_device_constants_and_ripple_basis():
    """transfer(device) / transfer(no device) in dB = gain + ripple coefficients @ ripple_basis (f >= 50 Hz)."""
    from poe.finger import finger_from_config
    from poe.sim.acoustics import AcousticModel

    finger = finger_from_config(SimConfig().finger)
    rng = np.random.default_rng(1)
    gain, ripple = rng.normal(0, 2, 6), rng.normal(0, 1, (6, 6))
    ac = AcousticsConfig(mic_gain_db=tuple(gain), mic_ripple_db=tuple(map(tuple, ripple)))
    model = AcousticModel(finger, ac, seed=0)
    V = np.asarray(finger.vertices)
    f = np.array([60.0, 300.0, 1000.0, 4000.0])
    ratio = 20 * np.log10(np.abs(model.transfer(V, f)) / np.abs(model.transfer(V, f, device=False)))
    assert np.allclose(ratio, gain[:, None] + ripple @ AcousticModel.ripple_basis(f), atol=1e-9)


def test_mic_height_offset_moves_only_that_mic():
    from poe.finger import finger_from_config
    from poe.sim.acoustics import AcousticModel

    finger = finger_from_config(SimConfig().finger)
    a = AcousticModel(finger, AcousticsConfig(), seed=0)
    b = AcousticModel(finger, AcousticsConfig(mic_height_offset=(0, 0, 4, 0, 0, 0)), seed=0)
    moved = np.flatnonzero(~np.isclose(a.mic_station, b.mic_station))
    assert moved.tolist() == [2] and b.mic_station[2] > a.mic_station[2]

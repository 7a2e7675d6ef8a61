"""contact_table.acoustic_contrast (what the audio carries about contact) on a case worked by hand."""

from __future__ import annotations

import numpy as np
import pytest

from poe.contact.table import acoustic_contrast, render_table


def hand_case():
    """Two microphones, two bins each; trajectory 0: free, contact, contact, free; trajectory 1:
    free, contact, free. Both episodes begin at the servo state of the free sample before them."""
    mics = np.array([[0.0, 0, 0], [100.0, 0, 0]])
    traj = np.array([0, 0, 0, 0, 1, 1, 1])
    contact = np.array([0, 1, 1, 0, 0, 1, 0], bool)
    servo = np.array([[100, 100], [100, 100], [100, 100], [500, 500], [100, 100], [100, 100], [520, 520]], float)
    x = np.zeros((7, 4))
    x[0] = 1.0
    x[1] = x[0] + [-2, -2, 1, 1]      # 5 mm from mic 0: -2 dB there, +1 dB at mic 1
    x[2] = x[0] + [-4, -4, 0, 0]      # paired with sample 0 too (sample 1 is a contact)
    x[3] = 2.0
    x[4] = 0.0
    x[5] = [0, 0, -3, -3]             # 15 mm from mic 1
    x[6] = 3.0
    loc = np.full((7, 3), np.nan)
    loc[1], loc[2], loc[5] = [5, 0, 0], [0, 5, 0], [100, 15, 0]
    return x, servo, contact, traj, loc, mics


def test_acoustic_contrast_by_hand():
    c = acoustic_contrast(*hand_case(), k=1)
    assert c["pairs"] == 3
    near = c["effect"]["0-12 mm"]
    assert near["n"] == 2
    assert near["nearest_mic_db"] == pytest.approx(-3.0)          # median of -2 and -4
    assert near["other_mics_abs_db"] == pytest.approx(0.5)        # median of |+1| and |0|
    assert near["per_bin_rms_db"] == pytest.approx((np.sqrt(2.5) + np.sqrt(8.0)) / 2)
    mid = c["effect"]["12-24 mm"]
    assert (mid["n"], mid["nearest_mic_db"], mid["other_mics_abs_db"]) == (1, pytest.approx(-3.0), pytest.approx(0.0))
    assert c["effect"][">= 24 mm"]["n"] == 0
    # floor, k = 1, other trajectories only: 0 -> 4 (+1), 3 -> 6 (-1), 4 -> 0 (-1), 6 -> 3 (+1)
    f = c["floor"]
    assert f["n"] == 4 and f["mic_abs_db"] == pytest.approx(1.0) and f["per_bin_rms_db"] == pytest.approx(1.0)
    assert f["spread_per_bin_db"] == pytest.approx(np.std([1, 2, 0, 3]))


def test_acoustic_contrast_pairs_only_at_the_same_servo_state():
    x, servo, contact, traj, loc, mics = hand_case()
    servo[5] += 20  # the second episode no longer starts at the free sample's servo state
    c = acoustic_contrast(x, servo, contact, traj, loc, mics, k=1, max_servo_ticks=8)
    assert c["pairs"] == 2 and c["effect"]["12-24 mm"]["n"] == 0


def test_contrast_section_renders():
    c = acoustic_contrast(*hand_case(), k=1)
    results = {"n_test": 7, "n_test_contacts": 3, "confidence": 0.95, "bootstrap_unit": "trajectory",
               "n_bootstrap": 0, "location_target": "material", "rows": {}, "ablation": {},
               "reference": {"loc_median_mm": 1.0, "loc_p90_mm": 2.0, "depth_mae_mm": 0.5, "force_mae_n": None},
               "contrast": c}
    md = render_table(results)
    assert "| 0-12 mm | 2 | -3.00 | 0.50 |" in md and "contact-free floor" in md


def test_paired_differences_against_direct_computation_and_pairing():
    from poe.contact.table import auroc, paired_differences

    rng = np.random.default_rng(0)
    y = rng.random(120) < 0.4
    groups = np.arange(120) // 4
    prob = {"ref": rng.random(120), "same": None, "better": y + 0.3 * rng.random(120)}
    prob["same"] = prob["ref"].copy()
    err = {"ref": rng.uniform(0, 20, 120), "same": None, "better": rng.uniform(0, 10, 120)}
    err["same"] = err["ref"].copy()
    out = paired_differences(prob, err, y, groups, "ref", 200, 0.95, 0)
    assert set(out) == {"same", "better"}
    b = out["better"]
    assert b["d_auroc"] == pytest.approx(auroc(prob["better"], y) - auroc(prob["ref"], y))
    assert b["d_loc_median_mm"] == pytest.approx(np.median(err["better"][y]) - np.median(err["ref"][y]))
    assert b["ci"]["d_auroc"][0] <= b["d_auroc"] <= b["ci"]["d_auroc"][1]
    # paired: a row equal to the reference differs by exactly 0 in every resample
    assert out["same"]["ci"]["d_auroc"] == [0.0, 0.0] and out["same"]["ci"]["d_loc_median_mm"] == [0.0, 0.0]


def test_contrast_per_feature_kind_uses_each_microphones_level_block(tmp_path):
    """contact_table.contrast_kinds: the power row equals the plain contrast, transfer+coherence's
    level block is transfer's |H1| (identical contrast), and the section renders every kind."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_estimator import make_contact_dataset

    from poe.contact.table import _contrast, _row_config
    from poe.contact.table_config import ContactTableSection
    from poe.data import open_dataset

    path = tmp_path / "c.h5"
    make_contact_dataset(path, n=60, reference=True)
    kinds = ["power", "transfer", "transfer+coherence", "relative"]
    sec = ContactTableSection(contrast_kinds=kinds)
    with open_dataset(path) as ds:
        plain = _contrast(ds, _row_config(sec.rows[0], sec))
        by_kind = {k: _contrast(ds, _row_config(sec.rows[0], sec, [f"features.kind={k}"])) for k in kinds}
    assert plain["pairs"] > 3 and plain["kind"] == "power"
    assert by_kind["power"]["floor"] == plain["floor"] and by_kind["power"]["effect"] == plain["effect"]
    assert by_kind["transfer+coherence"]["floor"] == by_kind["transfer"]["floor"]
    assert by_kind["transfer+coherence"]["effect"] == by_kind["transfer"]["effect"]
    assert by_kind["relative"]["floor"] != by_kind["transfer"]["floor"]
    results = {"n_test": 1, "n_test_contacts": 0, "confidence": 0.95, "bootstrap_unit": "trajectory",
               "n_bootstrap": 0, "location_target": "material", "rows": {}, "ablation": {},
               "reference": {"loc_median_mm": 1.0, "loc_p90_mm": 2.0, "depth_mae_mm": 0.5, "force_mae_n": None},
               "contrast": plain, "contrast_kinds": by_kind}
    md = render_table(results)
    for k in kinds:
        assert f"| {k} | " in md
    f = by_kind["transfer"]["floor"]
    assert f"| {f['mic_abs_db']:.2f} | {f['per_bin_rms_db']:.2f} |" in md
    with pytest.raises(ValueError, match=r"contrast_kinds: expected feature kinds from \['power', "):
        ContactTableSection(contrast_kinds=["H1"])


def test_table_with_a_transfer_row_paired_against_its_power_row(tmp_path):
    """A small contact table on a file with the drive: a transfer row trains, saves and reloads; its
    paired difference against the power row equals the difference of the two rows' own metrics."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).parent))
    from test_estimator import make_contact_dataset

    from poe.contact import ContactEstimator
    from poe.contact.table import run_contact_table
    from poe.contact.table_config import ContactRow, ContactTableSection
    from poe.data import open_dataset

    path = tmp_path / "c.h5"
    make_contact_dataset(path, n=100, reference=True)
    sec = ContactTableSection(
        rows=[ContactRow("MLP", overrides=["method=mlp"]),
              ContactRow("MLP, transfer", overrides=["method=mlp", "features.kind=transfer"])],
        train_overrides=["train.epochs=2"], ablation=[], n_bootstrap=30, figure=False,
        paired_pairs=[["MLP, transfer", "MLP"]], contrast_kinds=["transfer"])
    with open_dataset(path) as ds:
        res = run_contact_table(ds, sec, tmp_path / "out")
    a, b = res["rows"]["MLP, transfer"], res["rows"]["MLP"]
    (p,) = res["paired_pairs"]
    assert (p["row"], p["reference"]) == ("MLP, transfer", "MLP")
    assert p["d_auroc"] == pytest.approx(a["auroc"] - b["auroc"])
    assert p["d_loc_median_mm"] == pytest.approx(a["loc_median_mm"] - b["loc_median_mm"])
    assert len(p["ci"]["d_auroc"]) == 2
    est = ContactEstimator.load(tmp_path / "out" / "models" / "mlp_transfer")
    assert est.input.config.kind == "transfer" and est.input.background_transfer is not None
    md = (tmp_path / "out" / "table.md").read_text()
    assert "| MLP, transfer | MLP | " in md and "| transfer | " in md

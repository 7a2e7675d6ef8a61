import numpy as np
import pytest

from poe.config import load_config
from poe.experiments import EvalConfig
from poe.experiments.claims import check_claims
from poe.experiments.table1 import _pick_figure_samples, table_latex, table_markdown


def test_claims_follow_the_numbers():
    contact = np.array([True, False, False, True])
    per = {
        "Position-KNN": np.array([9.0, 2.0, 2.0, 9.0]),
        "POE-KNN": np.array([1.0, 3.0, 3.0, 1.0]),
        "POE-DeepSoRo": np.array([1.0, 1.0, 1.0, 10.0]),
        "POE-M -mic1": np.array([3.0, 3.0, 3.0, 3.0]),
        "POE-M -mic6": np.array([2.0, 2.0, 2.0, 2.0]),
        "POE-M": np.array([1.0, 1.0, 1.0, 4.0]),
    }
    claims = {c["claim"].split(" (")[0]: c["holds"] for c in check_claims(per, contact)}
    assert claims["POE-M has a lower maximum error than POE-DeepSoRo"] is True
    assert claims["Dropping mic1 hurts more than dropping mic6, and all mics are best"] is True
    assert claims["Position-KNN fails more under contact"] is True
    assert claims["POE-KNN fails more under contact"] is False
    assert claims["POE-KNN has a lower maximum error than Position-KNN"] is True
    per["POE-M"] = np.array([1.0, 1.0, 1.0, 11.0])
    per["POE-M -mic6"] = np.array([4.0, 4.0, 4.0, 4.0])
    claims = {c["claim"].split(" (")[0]: c["holds"] for c in check_claims(per, contact)}
    assert claims["POE-M has a lower maximum error than POE-DeepSoRo"] is False
    assert claims["Dropping mic1 hurts more than dropping mic6, and all mics are best"] is False
    none = check_claims({"POE-KNN": np.ones(3)}, np.zeros(3, bool))
    assert none[0]["holds"] is None


def test_figure_samples_mix_contact_and_free():
    contact = np.array([False] * 10 + [True] * 3)
    pos = _pick_figure_samples(contact, 4, 0)
    assert len(pos) == 4 and contact[pos].sum() == 2 and len(set(pos)) == 4
    assert len(_pick_figure_samples(np.zeros(5, bool), 4, 0)) == 4
    assert len(_pick_figure_samples(np.zeros(2, bool), 4, 0)) == 2


def test_table_rendering_quotes_ours_and_paper():
    results = {"source": "sim", "n_test": 3, "n_test_contact": 1, "claims": [
        {"claim": "X", "holds": True, "evidence": "e"}],
        "rows": [{"label": "POE-M", "input": "audio", "mean": 1.234, "max": 5.0, "median": 1.0, "q1": 0.5,
                  "q3": 2.0, "paper_mean": 4.91, "paper_max": 11.98}]}
    md = table_markdown(results)
    assert "| POE-M | audio | 1.23 | 5.00 | 1.00 | 0.50 | 2.00 | 4.91 | 11.98 |" in md
    assert "digital twin" in md and "**holds**" in md
    tex = table_latex(results)
    assert r"POE-M & audio & 1.23 & 5.00 & 4.91 & 11.98 \\" in tex


def test_shipped_eval_configs_load():
    t = load_config(EvalConfig, "configs/table1.yaml")
    assert [r.label for r in t.table1.rows] == ["Position-KNN", "POE-KNN", "POE-DeepSoRo", "POE-M -mic1",
                                                "POE-M -mic6", "POE-M"]
    assert t.table1.rows[-1].paper_max == 11.98
    a = load_config(EvalConfig, "configs/arap_study.yaml")
    assert a.task == "arap_study" and 5e-4 in a.arap_study.lams and 0.0 in a.arap_study.lams
    with pytest.raises(ValueError, match="unknown key 'table1.rowz'"):
        load_config(EvalConfig, "configs/table1.yaml", ["table1.rowz=1"])

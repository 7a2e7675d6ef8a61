"""The paper's qualitative claims, checked against measured Table I numbers."""

from __future__ import annotations

import numpy as np

__all__ = ["check_claims"]


def check_claims(per_sample: dict[str, np.ndarray], contact: np.ndarray) -> list[dict]:
    """Evaluate the paper's claims on per-sample errors.

    Parameters
    ----------
    per_sample : mapping label -> (n_test,) float
        Per-sample unidirectional Chamfer distance of each Table I row (same test samples).
    contact : (n_test,) bool
        Whether each test sample had probe contact.

    Returns
    -------
    list of dict(claim, holds (bool or None if not measurable), evidence (str))
    """
    claims = []
    deep, poem = per_sample.get("POE-DeepSoRo"), per_sample.get("POE-M")
    if deep is not None and poem is not None:
        claims.append({
            "claim": "POE-M has a lower maximum error than POE-DeepSoRo (paper: 11.98 vs 15.33 mm, -23.1%)",
            "holds": bool(np.max(poem) < np.max(deep)),
            "evidence": f"max POE-M {np.max(poem):.2f} mm vs POE-DeepSoRo {np.max(deep):.2f} mm "
                        f"({100 * (np.max(poem) / np.max(deep) - 1):+.1f}%)",
        })
    m1, m6 = per_sample.get("POE-M -mic1"), per_sample.get("POE-M -mic6")
    if m1 is not None and m6 is not None and poem is not None:
        claims.append({
            "claim": "Dropping mic1 hurts more than dropping mic6, and all mics are best "
                     "(paper mean: -mic1 5.46 > -mic6 5.05 > all 4.91 mm)",
            "holds": bool(np.mean(m1) > np.mean(m6) > np.mean(poem)),
            "evidence": f"mean -mic1 {np.mean(m1):.2f}, -mic6 {np.mean(m6):.2f}, all {np.mean(poem):.2f} mm",
        })
    contact = np.asarray(contact, bool)
    for label in ("Position-KNN", "POE-KNN"):
        v = per_sample.get(label)
        if v is None:
            continue
        if contact.any() and (~contact).any():
            c, f = float(np.mean(v[contact])), float(np.mean(v[~contact]))
            claims.append({
                "claim": f"{label} fails more under contact (paper, Fig. 7: large deviations with contact)",
                "holds": bool(c > f),
                "evidence": f"mean with contact {c:.2f} mm ({contact.sum()} samples) vs without {f:.2f} mm "
                            f"({(~contact).sum()} samples)",
            })
        else:
            claims.append({"claim": f"{label} fails more under contact", "holds": None,
                           "evidence": "the test split lacks contact or contact-free samples"})
    pos, aknn = per_sample.get("Position-KNN"), per_sample.get("POE-KNN")
    if pos is not None and aknn is not None:
        claims.append({
            "claim": "POE-KNN has a lower maximum error than Position-KNN (paper: 17.02 vs 20.21 mm)",
            "holds": bool(np.max(aknn) < np.max(pos)),
            "evidence": f"max POE-KNN {np.max(aknn):.2f} mm vs Position-KNN {np.max(pos):.2f} mm",
        })
    return claims

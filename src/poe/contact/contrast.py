"""What the audio carries about contact, as a description of the data (no learner)."""

from __future__ import annotations

import numpy as np

from .metrics import MIC_BANDS

__all__ = ["acoustic_contrast", "contrast_lines", "contrast_kinds_lines"]


def acoustic_contrast(audio, servo, contact, trajectory, location, mic_positions, *, k: int = 10,
                      max_servo_ticks: float = 8.0) -> dict:
    """What the audio carries about contact (a description of the data, no learner): the feature
    change caused by contact at a fixed servo state against the spread the servo state leaves.

    Parameters
    ----------
    audio : (n, m * f) float
        Acoustic features (dB), one block of ``f`` values per microphone, of every sample.
    servo : (n, 2) float
    contact : (n,) bool
    trajectory : (n,) int
        Samples in time order within each trajectory.
    location : (n, 3) float
        Rest-surface contact locations (NaN without contact).
    mic_positions : (m, 3) float
    k : int
        Neighbours of the contact-free reference.
    max_servo_ticks : float
        A contact is paired with the last contact-free sample before its episode in the same
        trajectory when their encoder positions differ by at most this (the hold it began in).

    Returns
    -------
    dict: ``effect`` per band of the contact's distance to the nearest microphone (n, the median
    per-microphone mean dB change at the nearest microphone, its median ``|.|`` at the other
    microphones, the median per-bin RMS change), and ``floor``: the same quantities for
    contact-free samples against the mean of their ``k`` nearest contact-free samples of *other*
    trajectories in standardised servo space (what the servo state does not explain), plus the
    across-sample std of the contact-free features (per bin and per-microphone mean).
    """
    x, s = np.asarray(audio, np.float64), np.asarray(servo, np.float64)
    y, traj = np.asarray(contact, bool), np.asarray(trajectory)
    mics = np.asarray(mic_positions, np.float64)
    m = len(mics)
    mic_mean = lambda a: a.reshape(len(a), m, -1).mean(2)
    rms = lambda a: np.sqrt((a ** 2).mean(1))
    pairs = []
    for i in np.flatnonzero(y):
        j = i - 1
        while j >= 0 and traj[j] == traj[i] and y[j]:
            j -= 1
        if j >= 0 and traj[j] == traj[i] and np.abs(s[i] - s[j]).max() <= max_servo_ticks:
            pairs.append((i, j))
    pairs = np.asarray(pairs, np.int64).reshape(-1, 2)
    change = x[pairs[:, 0]] - x[pairs[:, 1]]
    dist = np.linalg.norm(np.asarray(location)[pairs[:, 0]][:, None] - mics[None], axis=2)
    near, dmin = dist.argmin(1), dist.min(1)
    at = mic_mean(change)
    is_near = np.eye(m, dtype=bool)[near]
    effect = {}
    for lo, hi in MIC_BANDS:
        b = (dmin >= lo) & (dmin < hi)
        name = f"{lo:g}-{hi:g} mm" if np.isfinite(hi) else f">= {lo:g} mm"
        effect[name] = {"n": int(b.sum()),
                        "nearest_mic_db": float(np.median(at[b, near[b]])) if b.any() else None,
                        "other_mics_abs_db": float(np.median(np.abs(at[b][~is_near[b]]))) if b.any() else None,
                        "per_bin_rms_db": float(np.median(rms(change[b]))) if b.any() else None}
    free = np.flatnonzero(~y)
    z = (s - s[free].mean(0)) / np.where(s[free].std(0) > 0, s[free].std(0), 1.0)
    res = []
    for i in free:
        c = free[traj[free] != traj[i]]
        near_k = c[np.argsort(((z[c] - z[i]) ** 2).sum(1))[:k]]
        res.append(x[i] - x[near_k].mean(0))
    res = np.asarray(res)
    floor = {"n": len(free), "mic_abs_db": float(np.median(np.abs(mic_mean(res)))),
             "per_bin_rms_db": float(np.median(rms(res))),
             "spread_per_bin_db": float(np.sqrt((x[free].std(0) ** 2).mean())),
             "spread_mic_mean_db": float(np.sqrt((mic_mean(x[free]).std(0) ** 2).mean()))}
    return {"pairs": len(pairs), "k": int(k), "effect": effect, "floor": floor}


def contrast_lines(c: dict) -> list[str]:
    f = c["floor"]
    lines = ["", (f"What the audio carries about contact (all {c['pairs']} contacts paired with the contact-free "
                  "sample their episode began from, same servo state; no learner): per-microphone mean dB change"),
             "", ("| nearest mic | n | change at the nearest mic (dB) | |change| at the other mics (dB) | "
                  "per-bin RMS change (dB) |"), "|---|---:|---:|---:|---:|"]
    for name, e in c["effect"].items():
        if e["n"]:
            lines.append(f"| {name} | {e['n']} | {e['nearest_mic_db']:+.2f} | {e['other_mics_abs_db']:.2f} | "
                         f"{e['per_bin_rms_db']:.2f} |")
    lines.append(f"| contact-free floor: a sample against its {c['k']} nearest contact-free samples of other "
                 f"trajectories in servo space | {f['n']} | | {f['mic_abs_db']:.2f} (per mic) | "
                 f"{f['per_bin_rms_db']:.2f} |")
    lines.append(f"| contact-free spread across samples (std) | | | {f['spread_mic_mean_db']:.2f} (per mic) | "
                 f"{f['spread_per_bin_db']:.2f} |")
    return lines


def contrast_kinds_lines(by_kind: dict) -> list[str]:
    """Markdown: :func:`acoustic_contrast` of several feature kinds side by side (``{kind: result}``):
    the median change at the nearest microphone per band, the contact-free floor per microphone, and
    their ratio (how far contact stands out of what the servo state leaves unexplained)."""
    by_kind = {k: c for k, c in by_kind.items() if c}
    if not by_kind:
        return []
    bands = list(next(iter(by_kind.values()))["effect"])
    lines = ["", "The same description per feature kind (each microphone's level block: dB power, |H1| "
             "or the level relative to the mean over microphones; median change at the nearest microphone, "
             "dB, and in brackets its ratio to the contact-free floor per microphone):", "",
             "| features | " + " | ".join(f"nearest mic {b} (n)" for b in bands)
             + " | contact-free floor per mic (dB) | floor per-bin RMS (dB) |",
             "|---|" + "---:|" * (len(bands) + 2)]
    for kind, c in by_kind.items():
        f = c["floor"]
        cells = []
        for b in bands:
            e = c["effect"][b]
            cells.append("—" if not e["n"] else
                         f"{e['nearest_mic_db']:+.2f} ({abs(e['nearest_mic_db']) / f['mic_abs_db']:.1f}x, {e['n']})")
        lines.append(f"| {kind} | " + " | ".join(cells) + f" | {f['mic_abs_db']:.2f} | {f['per_bin_rms_db']:.2f} |")
    return lines

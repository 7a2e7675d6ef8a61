"""Make the pictures of docs/sim.md (the POE digital twin).

Usage::

    python scripts/sim_figures.py [--out docs/figures]

Writes sim_meshes.png, sim_cloud.png, sim_spectrograms.png, sim_transfer.png, sim_hysteresis.png,
sim_contact_episodes.png.
``--p1-p2`` instead prints the P1-vs-P2 bending table of the docs (needs felupe; P2 takes ~1 min);
``--acoustic-table`` the duct-resonance table.
"""

from __future__ import annotations

import argparse
from dataclasses import replace
import logging
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import spectrogram  # noqa: E402

from poe.sim.acoustics import AcousticModel  # noqa: E402
from poe.sim.camera import VirtualCamera  # noqa: E402
from poe.sim.config import SimConfig  # noqa: E402
from poe.sim.servo import mm_to_ticks  # noqa: E402
from poe.sim.arm import ArmRunner  # noqa: E402
from poe.sim.contact import probe_centre  # noqa: E402
from poe.sim.trajectories import sample_episode, _episode_steps  # noqa: E402
from poe.sim.twin import FingerTwin, Probe  # noqa: E402


def _ticks(twin, a_mm, b_mm):
    return mm_to_ticks(np.array([a_mm, b_mm]), twin.config.servo)


def _surface(ax, V, F, title, color="tab:orange", alpha=0.9):
    ax.plot_trisurf(V[:, 0], V[:, 1], V[:, 2], triangles=F, color=color, alpha=alpha, linewidth=0, shade=True)
    ax.set_title(title, fontsize=9)
    ax.set_xlim(-70, 70)
    ax.set_ylim(-70, 70)
    ax.set_zlim(0, 120)
    ax.set_box_aspect((1, 1, 0.9))
    ax.view_init(elev=12, azim=-60)
    ax.tick_params(labelsize=6)


def states(twin):
    """Rest, a +x bend, a diagonal bend, and a probe push: (title, surface, probe, contact point)."""
    rng = np.random.default_rng(0)
    out = [("rest", twin.surface(), None, None)]
    twin.reset()
    for a in np.linspace(0, 20, 5)[1:]:
        s = twin.step(_ticks(twin, a, 0), rng)
    out.append(("servo 1: +20 mm", s.surface, None, None))
    twin.reset()
    for a in np.linspace(0, 14, 4)[1:]:
        s = twin.step(_ticks(twin, a, a), rng)
    out.append(("both servos: +14 mm", s.surface, None, None))
    twin.reset()
    s = twin.step(_ticks(twin, 8, 0), rng)
    outer = np.asarray(twin.finger.outer_ids)
    V = s.surface
    target = np.array([0.0, -12.0, 70.0])
    vertex = int(outer[np.argmin(np.linalg.norm(V[outer] - target, axis=1))])
    point, inward = twin.probe_pose(vertex)
    for d in (3.0, 6.0, 9.0):
        s = twin.step(_ticks(twin, 8, 0), rng, Probe.sphere(probe_centre(point, inward, 6.0, d), 6.0))
    s.contact_point = point
    out.append(("probe 9 mm at -y", s.surface, s.probe, s.contact_point))
    twin.reset()
    return out


def _probe(ax, probe, color="tab:blue"):
    u, v = np.mgrid[0:2 * np.pi:16j, 0:np.pi:8j]
    r = probe.radius
    for c in {tuple(np.asarray(probe.a)), tuple(np.asarray(probe.b))}:
        ax.plot_surface(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                        c[2] + r * np.cos(v), color=color, alpha=0.8, linewidth=0)


def fig_meshes(twin, sts, out):
    F = np.asarray(twin.finger.faces)
    fig = plt.figure(figsize=(10, 3.2))
    for k, (title, V, probe, _) in enumerate(sts):
        ax = fig.add_subplot(1, len(sts), k + 1, projection="3d")
        if k:
            _surface(ax, np.asarray(twin.finger.vertices), F, "", color="0.7", alpha=0.15)
        _surface(ax, V, F, title)
        if probe is not None:
            _probe(ax, probe)
    fig.tight_layout()
    fig.savefig(out / "sim_meshes.png", dpi=72)
    plt.close(fig)


def fig_cloud(twin, sts, out):
    cam = VirtualCamera(twin.config.camera, twin.finger.faces)
    fig = plt.figure(figsize=(7, 3.4))
    for k, idx in enumerate((0, 2)):
        title, V, probe, _ = sts[idx]
        cloud, kp, vis = cam.observe(V, np.asarray(twin.finger.keypoint_ids), np.random.default_rng(1), probe)
        ax = fig.add_subplot(1, 2, k + 1, projection="3d")
        ax.scatter(V[:, 0], V[:, 1], V[:, 2], s=0.3, c="0.75", label="full mesh (ground truth)")
        ax.scatter(cloud[:, 0], cloud[:, 1], cloud[:, 2], s=0.6, c="tab:blue", label=f"camera cloud ({len(cloud)} pts)")
        gt = V[np.asarray(twin.finger.keypoint_ids)]
        ax.scatter(*gt[vis].T, s=25, c="red", label="markers seen")
        ax.scatter(*gt[~vis].T, s=25, facecolors="none", edgecolors="red", label="markers hidden")
        ax.set_title(f"{title}", fontsize=9)
        ax.view_init(elev=15, azim=np.degrees(np.arctan2(cam.eye[1], cam.eye[0])) + 40)
        ax.set_box_aspect((1, 1, 1.2))
        ax.tick_params(labelsize=6)
        if k == 0:
            ax.legend(fontsize=6, loc="upper left")
    fig.tight_layout()
    fig.savefig(out / "sim_cloud.png", dpi=72)
    plt.close(fig)


def fig_spectrograms(twin, sts, out):
    cfg = twin.config.acoustics
    model = AcousticModel(twin.finger, cfg, seed=0)
    fig, axes = plt.subplots(2, 6, figsize=(10, 3.6), sharex=True, sharey=True)
    for row, idx in enumerate((0, 2)):
        title, V, _, _ = sts[idx]
        y = model.record(V, cfg.n_clip, np.random.default_rng(3))
        for m in range(6):
            f, t, S = spectrogram(y[m], fs=cfg.sr, nperseg=256, noverlap=192, window=("tukey", 0.25))
            axes[row, m].pcolormesh(t, f / 1000, 10 * np.log10(S + 1e-14), shading="auto", vmin=-110, vmax=-50)
            if row == 0:
                axes[row, m].set_title(f"mic{m + 1}", fontsize=8)
        axes[row, 0].set_ylabel(f"{title}\nkHz", fontsize=7)
    for ax in axes.ravel():
        ax.tick_params(labelsize=6)
    fig.supxlabel("time (s)", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "sim_spectrograms.png", dpi=72)
    plt.close(fig)


def fig_transfer(twin, sts, out):
    model = AcousticModel(twin.finger, twin.config.acoustics, seed=0)
    f = np.linspace(100, 7900, 2000)
    fig, axes = plt.subplots(2, 3, figsize=(9, 4), sharex=True, sharey=True)
    for m, ax in enumerate(axes.ravel()):
        for (title, V, probe, cp), color in zip(sts, ("k", "tab:orange", "tab:green", "tab:blue")):
            H = model.transfer(V, f, contact_point=cp, contact_depth=9.0 if probe is not None else 0.0, device=False)
            ax.plot(f / 1000, 20 * np.log10(np.abs(H[m])), color=color, lw=0.8, label=title)
        ax.set_title(f"mic{m + 1}", fontsize=8)
        ax.tick_params(labelsize=6)
    axes[0, 0].legend(fontsize=6)
    fig.supxlabel("frequency (kHz)", fontsize=8)
    fig.supylabel("|H| (dB)", fontsize=8)
    fig.tight_layout()
    fig.savefig(out / "sim_transfer.png", dpi=72)
    plt.close(fig)


def _sweep(twin, path):
    rng = np.random.default_rng(0)
    twin.reset()
    rest = np.asarray(twin.finger.vertices)
    cap = rest[:, 2] > 104.0
    reading, x = [], []
    for a in path:
        s = twin.step(_ticks(twin, a, 0), rng)
        reading.append(s.servo_positions[0])
        x.append(s.surface[cap, 0].mean())
    twin.reset()
    return reading, x


def fig_hysteresis(twin, out):
    path = np.concatenate([np.linspace(0, 22, 12), np.linspace(22, -22, 23)[1:], np.linspace(-22, 22, 23)[1:]])
    fig, ax = plt.subplots(figsize=(4.2, 3))
    plain = replace(twin.config, servo=replace(twin.config.servo, channel_friction=0.0))
    for cfg, label in ((twin.config, f"capstan mu = {twin.config.servo.channel_friction:g} (default)"),
                       (plain, "mu = 0: play only")):
        reading, x = _sweep(FingerTwin(cfg) if cfg is not twin.config else twin, path)
        ax.plot(reading, x, ".-", lw=0.8, ms=3, label=label)
        r, x = np.asarray(reading, float), np.asarray(x)
        down, up = slice(11, 34), slice(33, None)        # 22 -> -22 and -22 -> 22 mm
        grid = np.linspace(max(r[down].min(), r[up].min()), min(r[down].max(), r[up].max()), 50)
        gap = np.interp(grid, r[down][::-1], x[down][::-1]) - np.interp(grid, r[up], x[up])
        print(f"hysteresis ({label}): tip-x gap at equal readings {np.abs(gap).min():.1f}-{np.abs(gap).max():.1f} mm")
    ax.set_xlabel("servo 1 encoder (ticks)", fontsize=8)
    ax.set_ylabel("tip x (mm)", fontsize=8)
    ax.set_title("routing friction: same reading, two shapes", fontsize=8)
    ax.legend(fontsize=6)
    ax.tick_params(labelsize=6)
    fig.tight_layout()
    fig.savefig(out / "sim_hysteresis.png", dpi=72)
    plt.close(fig)


def fig_episodes(twin, out, seeds=(3, 5, 11)):
    """Three arm contact episodes of the default twin: pre-contact shape, deepest push, end of sweep."""
    F = np.asarray(twin.finger.faces)
    cfg = twin.config
    fig = plt.figure(figsize=(10, 3.6))
    for k, seed in enumerate(seeds):
        rng = np.random.default_rng(seed)
        twin.reset()
        goal = _ticks(twin, *rng.uniform(-15, 15, 2))
        for _ in range(2):
            pre = twin.step(goal, rng)
        episode = sample_episode(cfg, rng)
        arm = ArmRunner(twin)
        if not arm.begin(episode):
            continue
        shots = []
        for step in _episode_steps(cfg, episode, goal, 0.0):
            state, reached = arm.step(step, rng)
            if step.phase != "retract":
                shots.append((state, reached, step.phase))
        deepest = max(shots, key=lambda t: t[1])
        ax = fig.add_subplot(1, len(seeds), k + 1, projection="3d")
        _surface(ax, pre.surface, F, "", color="0.7", alpha=0.25)
        _surface(ax, deepest[0].surface, F, "")
        _probe(ax, deepest[0].probe, color="tab:red")
        shift = np.linalg.norm(deepest[0].surface[np.asarray(twin.finger.vertices)[:, 2] > 104].mean(0)
                               - pre.surface[np.asarray(twin.finger.vertices)[:, 2] > 104].mean(0))
        el = np.degrees(np.arcsin(episode.direction[2]))
        ax.set_title(f"h {episode.height:.0f} mm, elev {el:.0f} deg, {deepest[2]}\n"
                     f"travel {deepest[1]:.1f} mm, {deepest[0].contact_force:.2f} N, tip moved {shift:.1f} mm",
                     fontsize=7)
        ax.set_box_aspect((1, 1, 0.9))
        # Look across the approach, so the end-effector is beside the finger, not behind it.
        ax.view_init(elev=12, azim=float(np.degrees(np.arctan2(episode.direction[1], episode.direction[0]))) + 90)
        ax.tick_params(labelsize=6)
    twin.reset()
    fig.tight_layout()
    fig.savefig(out / "sim_contact_episodes.png", dpi=72)
    plt.close(fig)


def acoustic_table(pulls=(12.0, 24.0)) -> None:
    """Duct resonances and per-mic spectral change of tendon bends (the acoustics table of the docs)."""
    from scipy.signal import find_peaks

    from poe.config import config_from_dict

    cfg = config_from_dict(SimConfig, {"servo": {"tendon_preload": [0.0, 0.0]}})
    twin = FingerTwin(cfg)
    model = AcousticModel(twin.finger, cfg.acoustics)
    freqs = np.linspace(100, 7900, 8000)
    cap = np.asarray(twin.finger.vertices)[:, 2] > 104.0

    def peaks(H):
        idx, _ = find_peaks(np.abs(H[0]))
        return freqs[idx][:3]

    twin.reset()
    rest = model.transfer(twin.surface(), freqs, device=False)
    print("rest: resonances", np.round(peaks(rest)).tolist())
    for pull in pulls:
        twin.reset()
        for k in range(1, 5):
            twin.solve(np.array([pull, 0.0, -pull, 0.0]) * k / 4)
        H = model.transfer(twin.surface(), freqs, device=False)
        change = np.abs(20 * np.log10(np.abs(H) / np.abs(rest))).mean(axis=1)
        print(f"tendon {pull:g} mm: tip x {twin.surface()[cap, 0].mean():.0f} mm, T {twin.tensions[0]:.1f} N, "
              f"resonances {np.round(peaks(H)).tolist()} ({100 * (peaks(H) / peaks(rest) - 1).mean():+.1f}%), "
              f"change per mic (dB) {np.round(change, 1).tolist()}")
    for T in (12.0, 32.0):
        H = model.transfer(np.asarray(twin.finger.vertices), freqs, temperature=T, device=False)
        print(f"rest at {T:g} C: {100 * (peaks(H) / peaks(rest) - 1).mean():+.1f}%")


def p1_p2_table(forces=(0.6, 1.5)) -> None:
    """Tip deflection of the finger under a tip force: this solver (P1) vs felupe P1 and P2."""
    import time

    import felupe as fem
    import scipy.sparse as sp

    from poe.finger import default_finger
    from poe.sim.equilibrium import solve_equilibrium
    from poe.sim.fem import ElasticBody, lame_parameters

    class DeadLoad:
        def __init__(self, f):
            self.f = f.ravel()

        def gradient_hessian(self, x):
            return -self.f, sp.csr_matrix((self.f.size, self.f.size))

    nodes, tets = default_finger().volume_mesh(6.0)
    E, nu = 0.5, 0.45
    mu, lam = lame_parameters(E, nu)
    top = nodes[:, 2] > 100.0
    for F in forces:
        for scale in (1.0, 0.75):
            body = ElasticBody(nodes, tets, E * scale, nu)
            free = np.repeat(nodes[:, 2] > 1e-6, 3)
            m = nodes[:, 2] > 104.0
            x, t = nodes.copy(), time.perf_counter()
            for k in range(1, 6):
                load = np.zeros_like(nodes)
                load[m, 0] = F * k / 5 / m.sum()
                x = solve_equilibrium(body, x, free, contacts=[DeadLoad(load)], tol_force=1e-5).x
            print(f"F={F} N  poe P1 (E x {scale}): tip x = {x[top, 0].mean():.2f} mm ({time.perf_counter() - t:.1f} s)")
        for quadratic in (False, True):
            mesh = fem.Mesh(nodes, tets, "tetra")
            if quadratic:
                mesh = fem.mesh.add_midpoints_edges(mesh)
                mesh.update(cell_type="tetra10")
                region = fem.RegionQuadraticTetra(mesh)
            else:
                region = fem.RegionTetra(mesh)
            field = fem.FieldContainer([fem.Field(region, dim=3)])
            solid = fem.SolidBody(fem.NeoHookeCompressible(mu=mu, lmbda=lam), field)
            bounds = {"fixed": fem.Boundary(field[0], mask=mesh.points[:, 2] < 1e-6)}
            tip = np.flatnonzero(mesh.points[:, 2] > 104.0)
            values = np.zeros((len(tip), 3))
            values[:, 0] = F / len(tip)
            load = fem.PointLoad(field, tip, values=values)
            step = fem.Step(items=[solid, load], ramp={load: [values * s for s in np.linspace(0, 1, 11)[1:]]},
                            boundaries=bounds)
            t = time.perf_counter()
            fem.Job(steps=[step]).evaluate(tol=1e-6, verbose=0)
            xx = mesh.points + field[0].values
            sel = mesh.points[:, 2] > 100.0
            print(f"F={F} N  felupe {'P2' if quadratic else 'P1'} ({len(mesh.points)} nodes): "
                  f"tip x = {xx[sel, 0].mean():.2f} mm ({time.perf_counter() - t:.1f} s)")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--out", default="docs/figures")
    p.add_argument("--p1-p2", action="store_true", help="print the P1-vs-P2 table instead of drawing")
    p.add_argument("--acoustic-table", action="store_true", help="print the acoustics table instead of drawing")
    args = p.parse_args(argv)
    logging.basicConfig(level=logging.INFO)
    if args.p1_p2:
        p1_p2_table()
        return 0
    if args.acoustic_table:
        acoustic_table()
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    twin = FingerTwin(SimConfig())
    sts = states(twin)
    fig_meshes(twin, sts, out)
    fig_cloud(twin, sts, out)
    fig_spectrograms(twin, sts, out)
    fig_transfer(twin, sts, out)
    fig_hysteresis(twin, out)
    fig_episodes(twin, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

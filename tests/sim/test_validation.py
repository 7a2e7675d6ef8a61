"""Validation of the twin's mechanics against independent oracles (issue 14).

- a lateral push with slack tendons against the small-deflection cantilever of the finger's own
  tapered hollow section (Euler-Bernoulli and Timoshenko, numerical quadrature);
- a large tip deflection against a tapered elastica (shooting on the inextensible rod ODE);
- the arm's force limit and the probe's penetration in a contact episode; a push against a taut
  tendon moves the finger less than a push towards its slack side;
- capstan friction: the direction-dependent tip difference grows with the bend.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.integrate import quad, solve_ivp

from poe.sim.arm import ArmRunner
from poe.sim.equilibrium import solve_equilibrium
from poe.sim.servo import mm_to_ticks
from poe.sim.testing import tiny_config
from poe.sim.trajectories import ArmEpisode, Step
from poe.sim.twin import FingerTwin, Probe

E_TRUE = 0.5  # MPa: the P1 correction makes the coarse mesh behave like the material itself


@pytest.fixture(scope="module")
def slack_twin():
    """The tiny twin with every tendon 3 mm slack at the centre pose (no tendon load in small pushes)."""
    return FingerTwin(tiny_config(servo={"tendon_preload": [-3.0, -3.0]}))


def _section(finger):
    nu = 0.45

    def ro(z):
        return float(finger.outer_radius(z))

    def ri(z):
        return float(finger.cavity_radius(z)) if z <= finger.config.cavity_depth else 0.0

    def EI(z):
        return E_TRUE * np.pi / 4 * (ro(z) ** 4 - ri(z) ** 4)

    def kGA(z):  # Cowper's shear coefficient of a hollow circle
        m = ri(z) / ro(z)
        k = 6 * (1 + nu) * (1 + m * m) ** 2 / ((7 + 6 * nu) * (1 + m * m) ** 2 + (20 + 12 * nu) * m * m)
        return k * E_TRUE / (2 * (1 + nu)) * np.pi * (ro(z) ** 2 - ri(z) ** 2)

    return EI, kGA


def _tip(V, V0, rest=None):
    """Displacement (3,) of the tip cap (rest height > 104 mm) from ``V0`` to ``V``."""
    cap = (V0 if rest is None else rest)[:, 2] > 104.0
    return V[cap].mean(axis=0) - V0[cap].mean(axis=0)


@pytest.mark.parametrize("height", [60.0, 85.0])
def test_lateral_push_matches_tapered_cantilever(slack_twin, height):
    tw = slack_twin
    tw.reset()
    f = tw.finger
    V0 = np.asarray(f.vertices)
    outer = np.asarray(f.outer_ids)
    vid = outer[np.argmin(np.linalg.norm(V0[outer] - [float(f.outer_radius(height)), 0.0, height], axis=1))]
    probe = Probe.sphere(V0[vid] + np.array([-1.0, 0.0, 0.0]) * (1.4 - 6.0), 6.0)  # 1.4 mm into the +x side
    state = tw.step(np.array([2048, 2048]), np.random.default_rng(0), probe)
    assert state.result.converged and np.all(state.tensions == 0)
    F = tw.contact(probe).force_vector(tw.x)[0]
    tip = _tip(state.surface, V0)[0]
    EI, kGA = _section(f)
    L = V0[V0[:, 2] > 104.0, 2].mean()
    bending = quad(lambda z: (height - z) * (L - z) / EI(z), 0, height, limit=200)[0]  # Maxwell-Betti
    shear = quad(lambda z: 1 / kGA(z), 0, height, limit=200)[0]
    assert F < -0.03
    # Between Euler-Bernoulli (no shear) and Timoshenko, with 7% either side.
    assert 0.93 * F * bending >= tip >= 1.07 * F * (bending + shear)


def _dead_tip_load(tw, force, substeps):
    nodes = tw.nodes
    sel = nodes[:, 2] > 104.0

    class Dead:
        def __init__(self, g):
            self.g = g

        def gradient_hessian(self, x):
            return self.g, sp.csr_matrix((self.g.size, self.g.size))

    x = nodes.copy()
    for k in range(1, substeps + 1):
        g = np.zeros_like(nodes)
        g[sel, 0] = -force * k / substeps / sel.sum()
        res = solve_equilibrium(tw.body, x, tw.free, contacts=[Dead(g.ravel())], tol_force=1e-5)
        assert res.converged
        x = res.x
    return _tip(tw.W_surface @ x, np.asarray(tw.finger.vertices)), nodes[sel, 2].mean()


def _elastica_tip(EI, L, F):
    """Tip (x, z) of an inextensible clamped rod of bending stiffness EI(s) under a dead tip load F along x."""
    zL = L
    for _ in range(60):
        sol = solve_ivp(lambda s, y: [F * (zL - y[2]) / EI(s), np.sin(y[0]), np.cos(y[0])], (0, L), [0, 0, 0],
                        rtol=1e-9, atol=1e-9)
        if abs(sol.y[2, -1] - zL) < 1e-8:
            break
        zL = sol.y[2, -1]
    return sol.y[1, -1], sol.y[2, -1] - L


def test_large_deflection_matches_tapered_elastica(slack_twin):
    """Tip load of 1.5 N (tip 45 mm over): FEM stiffening and shape vs the elastica of the same section."""
    tw = slack_twin
    EI, _ = _section(tw.finger)
    small, L = _dead_tip_load(tw, 0.05, 1)
    large, _ = _dead_tip_load(tw, 1.5, 6)
    ex, ez = _elastica_tip(EI, L, 1.5)
    lin = quad(lambda z: (L - z) ** 2 / EI(z), 0, L, limit=200)[0]
    # Stiffening (large / linear deflection): FEM 0.787, elastica 0.765 when written.
    assert large[0] / (30 * small[0]) == pytest.approx(ex / (1.5 * lin), rel=0.04)
    assert large[0] == pytest.approx(ex, rel=0.07)
    assert large[2] == pytest.approx(ez, rel=0.04)          # the tip drops with the bend (13 mm)


def _episode(twin, direction, height=70.0, travel=30.0, sweep=None):
    return ArmEpisode(direction=np.asarray(direction, float), height=height, travel=travel,
                      sweep=np.zeros(3) if sweep is None else np.asarray(sweep, float))


def _run_episode(twin, goal, episode, phases):
    arm = ArmRunner(twin)
    assert arm.begin(episode)
    rng = np.random.default_rng(0)
    states = []
    for k, (phase, tf, sf) in enumerate(phases):
        states.append(arm.step(Step(goal_ticks=goal, episode=episode, travel_fraction=tf, sweep_fraction=sf,
                                    phase=phase, new_contact=k == 0), rng)[0])
    return states


def test_force_limit_and_penetration_in_an_episode():
    cfg = tiny_config(contact={"force_limit": 0.8})
    tw = FingerTwin(cfg)
    goal = mm_to_ticks(np.array([8.0, 0.0]), cfg.servo)
    tw.step(goal, np.random.default_rng(0))
    states = _run_episode(tw, goal, _episode(tw, [1.0, 0.0, 0.0], height=50.0, sweep=[0.0, 8.0, 0.0]),
                          [("push", 0.5, 0.0), ("push", 1.0, 0.0), ("sweep", 1.0, 1.0), ("retract", 0.5, 1.0)])
    forces = np.array([s.contact_force for s in states])
    assert np.all(forces <= 0.8) and forces.max() > 0.85 * 0.8       # the limit was reached and respected
    assert any(s.backoff > 0 for s in states)                        # the arm stopped short of 30 mm
    assert max(s.penetration for s in states) < 1.0                  # mm, penalty 5 N/mm per vertex
    assert all(s.result.converged for s in states)


def test_pushing_against_a_taut_tendon_moves_the_finger_less():
    """Tendon 0 pretensioned (0.25 mm), the others 3 mm slack; the arm pushes at 0.4 N.

    Pushed away from tendon 0's side its channel lengthens and the tendon resists; pushed
    towards it, the tendon unloads and goes slack, so the finger moves further.
    """
    cfg = tiny_config(contact={"force_limit": 0.4})
    tw = FingerTwin(cfg)
    tw.preload = np.array([0.25, -3.0, -3.0, -3.0])
    a = tw.finger.tendon_paths[0][-1].copy()
    a[2] = 0.0
    a /= np.linalg.norm(a)
    goal = np.full(2, float(cfg.servo.center_tick))
    rest = np.asarray(tw.finger.vertices)
    moved = {}
    for name, direction in (("towards slack side", -a), ("against taut tendon", a)):
        tw.reset()
        before = tw.step(goal, np.random.default_rng(0)).surface
        assert tw.tensions[0] > 0 and np.all(tw.tensions[1:] == 0)
        states = _run_episode(tw, goal, _episode(tw, direction), [("push", 1.0, 0.0)])
        assert states[-1].contact_force == pytest.approx(0.4, rel=0.15)
        moved[name] = float(np.linalg.norm(_tip(states[-1].surface, before, rest)))
    assert moved["against taut tendon"] < 0.8 * moved["towards slack side"]


def _direction_gap(cfg, pull):
    """Tip distance between approaching a servo-1 goal of ``pull`` mm from below and from above."""
    tw = FingerTwin(cfg)
    tips = []
    for path in ([0.5 * pull, pull - 4.0, pull], [pull + 4.0, pull + 6.0, pull + 4.0, pull]):
        tw.reset()
        for mm in path:
            state = tw.step(mm_to_ticks(np.array([mm, 0.0]), cfg.servo), np.random.default_rng(0))
        tips.append(_tip(state.surface, np.asarray(tw.finger.vertices)))
    return float(np.linalg.norm(tips[0] - tips[1]))


def test_capstan_friction_widens_the_dead_band_with_the_bend():
    base = {"tendon_preload": [0.0, 0.0]}
    rubbing = tiny_config(servo={**base, "channel_friction": 0.6})
    plain = tiny_config(servo={**base, "channel_friction": 0.0})
    small, large = _direction_gap(rubbing, 6.0), _direction_gap(rubbing, 18.0)
    small0, large0 = _direction_gap(plain, 6.0), _direction_gap(plain, 18.0)
    assert small > small0 and large > large0                      # friction adds to the play
    assert large / small > 1.2 * (large0 / small0)               # ... and more so at the larger bend


def test_capsule_end_effector_episode():
    """A capsule end-effector: first touch from its whole length, force limit, and the camera segments it out."""
    from poe.sim.camera import VirtualCamera
    from poe.sim.config import TwinCameraConfig
    from poe.sim.contact import first_touch, segment_distance

    pts = np.array([[0.0, 10.0, 0.0], [0.0, -30.0, 0.0]])
    # Moving along +x from x = -20: a sphere misses both points; a capsule along y (half length 25,
    # radius 6) first touches (0, 10, 0) when its axis reaches x = -6, i.e. after 14 mm (the other at 16.7).
    assert first_touch(pts, [-20.0, 0.0, 0.0], [1.0, 0, 0], 6.0) is None
    s = first_touch(pts, [-20.0, 0.0, 0.0], [1.0, 0, 0], 6.0, axis=np.array([0.0, 1.0, 0.0]), half_length=25.0)
    assert s == pytest.approx(20.0 - 6.0, abs=0.01)
    cfg = tiny_config(contact={"shape": "capsule", "capsule_length": 30.0, "force_limit": 1.0})
    tw = FingerTwin(cfg)
    goal = np.full(2, float(cfg.servo.center_tick))
    tw.step(goal, np.random.default_rng(0))
    ep = ArmEpisode(direction=np.array([0.0, -1.0, 0.0]), height=80.0, travel=15.0, sweep=np.zeros(3),
                    axis=np.array([0.0, 0.0, 1.0]))
    states = _run_episode(tw, goal, ep, [("push", 0.5, 0.0), ("push", 1.0, 0.0)])
    assert all(0 < s.contact_force <= 1.0 for s in states)
    probe = states[-1].probe
    assert np.linalg.norm(np.asarray(probe.b) - probe.a) == pytest.approx(30.0)
    cam = VirtualCamera(TwinCameraConfig(nuisances=False), tw.finger.faces)
    cloud, _, _ = cam.observe(states[-1].surface, np.asarray(tw.finger.keypoint_ids), np.random.default_rng(0), probe)
    assert segment_distance(cloud.astype(float), probe.a, probe.b)[0].min() > probe.radius - 1.0

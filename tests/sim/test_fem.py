"""FEM: derivatives against finite differences, Euler-Bernoulli cantilever, mirror-symmetric pulls."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp

from poe.finger import default_finger
from poe.finger.volume import mesh_revolved
from poe.sim.equilibrium import solve_equilibrium
from poe.sim.fem import ElasticBody, lame_parameters
from poe.sim.tendons import Cable


class DeadLoad:
    """A constant nodal force (energy -f . x) for the solver."""

    def __init__(self, f):
        self.f = np.asarray(f, dtype=float).ravel()

    def gradient_hessian(self, x):
        return -self.f, sp.csr_matrix((self.f.size, self.f.size))


def _small_block():
    nodes = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1.0]])
    tets = np.array([[0, 1, 2, 3], [1, 2, 3, 4]])
    return nodes, tets


def test_lame_parameters_known_values():
    mu, lam = lame_parameters(1.0, 0.25)
    assert mu == pytest.approx(0.4)
    assert lam == pytest.approx(0.4)
    with pytest.raises(ValueError, match=r"poisson_ratio must be in \[0, 0.5\)"):
        lame_parameters(1.0, 0.5)


def test_elastic_body_validates_shapes():
    with pytest.raises(ValueError, match=r"nodes: expected shape \(p, 3\), got \(4, 2\)"):
        ElasticBody(np.zeros((4, 2)), np.array([[0, 1, 2, 3]]), 1.0, 0.3)
    nodes, tets = _small_block()
    with pytest.raises(ValueError, match="inverted or degenerate"):
        ElasticBody(nodes, tets[:, [1, 0, 2, 3]], 1.0, 0.3)


def test_gradient_and_hessian_match_finite_differences():
    nodes, tets = _small_block()
    body = ElasticBody(nodes, tets, 0.5, 0.45)
    rng = np.random.default_rng(1)
    x = nodes + 0.08 * rng.standard_normal(nodes.shape)
    g, H = body.gradient_hessian(x)
    h = 1e-6
    fd = np.zeros(x.size)
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        fd[i] = (body.energy(x + e.reshape(x.shape)) - body.energy(x - e.reshape(x.shape))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-8)
    Hfd = np.zeros((x.size, x.size))
    for i in range(x.size):
        e = np.zeros(x.size)
        e[i] = h
        gp, _ = body.gradient_hessian(x + e.reshape(x.shape), hessian=False)
        gm, _ = body.gradient_hessian(x - e.reshape(x.shape), hessian=False)
        Hfd[:, i] = (gp - gm) / (2 * h)
    np.testing.assert_allclose(H.toarray(), Hfd, rtol=1e-4, atol=1e-7)
    # The projected tangent is positive semi-definite.
    _, Hp = body.gradient_hessian(x, project=True)
    assert np.linalg.eigvalsh(Hp.toarray()).min() > -1e-10


def test_rest_state_has_zero_force_and_energy():
    nodes, tets = _small_block()
    body = ElasticBody(nodes, tets, 0.5, 0.45)
    g, _ = body.gradient_hessian(nodes)
    assert body.energy(nodes) == pytest.approx(0.0, abs=1e-12)
    np.testing.assert_allclose(g, 0.0, atol=1e-12)


def test_cantilever_tip_load_matches_euler_bernoulli():
    """Solid straight cylinder R=5, L=80 mm, small tip load: deflection within 10% of F L^3 / 3EI."""
    R, L, E, nu, F = 5.0, 80.0, 0.5, 0.3, 0.002
    nodes, tets = mesh_revolved(np.array([[0, 0], [R, 0], [R, L], [0, L]], float), 2.0)
    body = ElasticBody(nodes, tets, E, nu)
    free = np.repeat(nodes[:, 2] > 1e-9, 3)
    tip = np.flatnonzero(nodes[:, 2] > L - 1e-9)
    f = np.zeros_like(nodes)
    f[tip, 0] = F / len(tip)
    res = solve_equilibrium(body, nodes, free, contacts=[DeadLoad(f)], tol_force=1e-7)
    assert res.converged
    deflection = res.x[tip, 0].mean()
    expected = F * L**3 / (3 * E * np.pi * R**4 / 4)
    assert deflection == pytest.approx(expected, rel=0.10)


@pytest.fixture(scope="module")
def finger_fem():
    f = default_finger()
    nodes, tets = f.volume_mesh(6.0)
    body = ElasticBody(nodes, tets, 0.5, 0.45)
    free = np.repeat(nodes[:, 2] > 1e-6, 3)
    cables = [Cable(nodes, tets, p) for p in f.tendon_paths]
    return nodes, body, free, cables


def _pull(finger_fem, targets):
    nodes, body, free, cables = finger_fem
    res = solve_equilibrium(body, nodes, free, cables, targets=np.asarray(targets, float), cable_stiffness=40.0)
    assert res.converged
    return res


def test_tendon_pull_meets_its_displacement_and_bends_toward_it(finger_fem):
    nodes, _, _, cables = finger_fem
    res = _pull(finger_fem, [12.0, 0.0, -12.0, 0.0])
    # Constraint: pulled-in length = command - stretch T/k.
    assert cables[0].displacement(res.x) == pytest.approx(12.0 - res.tensions[0] / 40.0, abs=5e-3)
    assert res.tensions[0] > 0 and res.tensions[2] == 0.0   # the released antagonist is slack
    tip = np.argmax(nodes[:, 2])
    assert res.x[tip, 0] > 15.0                              # bends toward +x (tendon 0)
    assert abs(res.x[tip, 1]) < 0.05 * res.x[tip, 0]


def test_opposite_pulls_give_mirror_images(finger_fem):
    nodes = finger_fem[0]
    a = _pull(finger_fem, [10.0, 0.0, -10.0, 0.0]).x
    b = _pull(finger_fem, [-10.0, 0.0, 10.0, 0.0]).x
    tip = np.argmax(nodes[:, 2])
    mirrored = b[tip] * [-1, 1, 1]
    deflection = np.linalg.norm(a[tip] - nodes[tip])
    # The unstructured mesh is not exactly symmetric: allow 3% of the deflection.
    assert np.linalg.norm(a[tip] - mirrored) < 0.03 * deflection
    c = _pull(finger_fem, [0.0, 10.0, 0.0, -10.0]).x
    d = _pull(finger_fem, [0.0, -10.0, 0.0, 10.0]).x
    assert np.linalg.norm(c[tip] - d[tip] * [1, -1, 1]) < 0.03 * deflection
    # A quarter-turn symmetry too: +y pull ~ +x pull rotated by 90 degrees.
    rot = np.array([-a[tip, 1], a[tip, 0], a[tip, 2]])
    assert np.linalg.norm(c[tip] - rot) < 0.03 * deflection


def test_large_deflection_matches_felupe():
    """Same P1 mesh, same neo-Hookean law, large tip load: our Newton solver vs felupe's."""
    fem = pytest.importorskip("felupe")
    R, L, E, nu, F = 5.0, 60.0, 0.5, 0.45, 0.1
    nodes, tets = mesh_revolved(np.array([[0, 0], [R, 0], [R, L], [0, L]], float), 3.0)
    tip = np.flatnonzero(nodes[:, 2] > L - 1e-9)
    body = ElasticBody(nodes, tets, E, nu)
    free = np.repeat(nodes[:, 2] > 1e-9, 3)
    x = nodes.copy()
    for k in range(1, 6):
        f = np.zeros_like(nodes)
        f[tip, 0] = F * k / 5 / len(tip)
        res = solve_equilibrium(body, x, free, contacts=[DeadLoad(f)], tol_force=1e-8)
        x = res.x
    ours = x[tip].mean(axis=0)
    assert ours[0] > 0.25 * L                       # a large deflection
    mu, lam = lame_parameters(E, nu)
    mesh = fem.Mesh(nodes, tets, "tetra")
    field = fem.FieldContainer([fem.Field(fem.RegionTetra(mesh), dim=3)])
    solid = fem.SolidBody(fem.NeoHookeCompressible(mu=mu, lmbda=lam), field)
    bounds = {"fixed": fem.Boundary(field[0], mask=nodes[:, 2] < 1e-9)}
    values = np.zeros((len(tip), 3))
    values[:, 0] = F / len(tip)
    load = fem.PointLoad(field, tip, values=values)
    step = fem.Step(items=[solid, load], ramp={load: [values * s for s in np.linspace(0, 1, 11)[1:]]},
                    boundaries=bounds)
    fem.Job(steps=[step]).evaluate(tol=1e-8, verbose=0)
    theirs = (nodes + field[0].values)[tip].mean(axis=0)
    np.testing.assert_allclose(ours, theirs, atol=1e-3 * L)

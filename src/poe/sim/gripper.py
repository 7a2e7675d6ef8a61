"""A gripper twin: N single-finger twins on a palm, a grasped object, one multi-speaker recording.

Each finger is the single-finger twin (:class:`poe.sim.twin.FingerTwin`: its FEM, tendons, servo
play) with its own dataset seed ``seed + 1000 i`` (tendon preload, device scatter, random streams)
and its own servo trajectory; the arm's probe is replaced by the trajectory's grasped object
(:mod:`poe.sim.grasp`), seen by every finger through its mounting pose. Finger-finger contact is
opt-in (``finger_contact``, :mod:`poe.sim.gripper_contact`); the object's occlusion of the camera is
not modelled (docs/gripper.md). The audio of finger i is
its own speaker through the single-finger acoustics plus every other speaker through
:mod:`poe.sim.crosstalk`; what the speakers play is the excitation scheme (:mod:`poe.audio.excitation`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import numpy as np

from ..audio.excitation import ExcitationConfig, drives
from ..config import OMIT_IF_DEFAULT
from ..finger.gripper import GripperConfig
from .acoustics import AcousticModel
from .config import SimConfig
from .crosstalk import CrossTalkConfig, cross_impulse_responses
from .equilibrium import solve_equilibrium
from .grasp import GraspConfig, GraspObject, ObjectContact
from .gripper_contact import FingerContactConfig, FingerPairContact, solve_coupled, touching_groups
from .twin import FingerTwin

__all__ = ["GripperSimConfig", "finger_seed", "finger_sim_config", "GripperTwin", "FingerAudioState",
           "gripper_record", "grasp_rng"]


@dataclass
class GripperSimConfig:
    """A gripper dataset: the finger twin (``sim``, every finger alike), the palm, objects, cross-talk, drives.

    ``sim.n_samples`` and ``sim.trajectory`` set the run size (one gripper sample = one sample of
    every finger); ``sim.contact`` (the arm) is unused: a gripper has its grasped object instead.
    ``finger_contact.enabled``: the touching fingers are solved together with a penalty contact
    between them (:mod:`poe.sim.gripper_contact`); off (the default), each finger alone.
    """

    name: str = "gripper"
    sim: SimConfig = field(default_factory=SimConfig)
    gripper: GripperConfig = field(default_factory=GripperConfig)
    grasp: GraspConfig = field(default_factory=GraspConfig)
    crosstalk: CrossTalkConfig = field(default_factory=CrossTalkConfig)
    excitation: ExcitationConfig = field(default_factory=ExcitationConfig)
    # opt-in finger-finger contact (poe.sim.gripper_contact); left out of the config (and its hash)
    # while off, so existing gripper datasets keep theirs
    finger_contact: FingerContactConfig = field(default_factory=FingerContactConfig,
                                                metadata={OMIT_IF_DEFAULT: True})

    def __post_init__(self) -> None:
        if not self.name or any(c in self.name for c in "/\\ "):
            raise ValueError(f"GripperSimConfig.name must be a non-empty file-name-safe string, got {self.name!r}")


def finger_seed(seed: int, finger: int) -> int:
    """Dataset seed of finger ``finger`` (finger 0 keeps the gripper's seed)."""
    return int(seed) + 1000 * int(finger)


def finger_sim_config(cfg: GripperSimConfig, finger: int) -> SimConfig:
    """The single-finger twin config of finger ``finger``: its seed, no arm episodes."""
    s = cfg.sim
    return dataclasses.replace(s, name=f"{cfg.name}-f{finger}", seed=finger_seed(s.seed, finger),
                               contact=dataclasses.replace(s.contact, episode_probability=0.0))


def grasp_rng(seed: int, trajectory: int) -> np.random.Generator:
    """The object stream of one gripper trajectory (independent of every finger's streams)."""
    return np.random.default_rng(np.random.SeedSequence([int(seed), 3, int(trajectory), 41]))


@dataclass
class FingerAudioState:
    """What one finger's acoustics read of a sample (as a file stores it: float32 mesh etc.)."""

    mesh: np.ndarray
    contact: bool
    contact_point: np.ndarray
    contact_depth: float
    tension: np.ndarray
    temperature: float

    @property
    def vertices(self) -> np.ndarray:
        return np.asarray(self.mesh, np.float32).astype(np.float64)

    @property
    def contact_args(self) -> tuple:
        if not self.contact:
            return None, 0.0
        return np.asarray(self.contact_point, np.float32).astype(np.float64), float(np.float32(self.contact_depth))


class GripperTwin:
    """N finger twins, their mounting poses and acoustic models."""

    def __init__(self, cfg: GripperSimConfig):
        self.config = cfg
        self.poses = cfg.gripper.mounting_poses()
        self.finger_configs = [finger_sim_config(cfg, i) for i in range(cfg.gripper.n_fingers)]
        self.twins = [FingerTwin(c) for c in self.finger_configs]
        self.acoustics = [AcousticModel(t.finger, c.acoustics, seed=c.seed) for t, c in zip(self.twins, self.finger_configs)]
        self._touching: set[int] = set()

    def reset(self) -> None:
        """Every finger at rest (:meth:`FingerTwin.reset`), no finger touching another."""
        for t in self.twins:
            t.reset()
        self._touching = set()

    @property
    def n_fingers(self) -> int:
        return len(self.twins)

    def rest_surfaces_palm(self) -> list[np.ndarray]:
        """Each finger's rest outer surface points in the palm frame."""
        return [p.to_palm(t.W_outer @ t.nodes) for p, t in zip(self.poses, self.twins)]

    def step_finger(self, i: int, goal_ticks: np.ndarray, rng: np.random.Generator, obj: GraspObject | None):
        """Servo command of finger ``i`` with the object held: (state dict, contact)."""
        twin = self.twins[i]
        goal = np.round(np.asarray(goal_ticks, dtype=float))
        targets = twin.servo.tendon_targets(goal, twin.tensions, twin.bends())
        contact = None if obj is None else ObjectContact(twin.W_outer, obj.in_finger_frame(self.poses[i]),
                                                          self.config.grasp.stiffness)
        res = self._solve_alone(i, twin.x, targets + twin.preload, contact)
        return self._state(i, goal, rng, contact, res)

    def _state(self, i: int, goal: np.ndarray, rng: np.random.Generator, contact, res) -> dict:
        """Finger ``i``'s state dict after its solve ``res`` (its encoder readings drawn from ``rng``)."""
        twin = self.twins[i]
        force = contact.force(twin.x) if contact is not None else 0.0
        point = contact.deepest_point(twin.x) if contact is not None and force > 0 else None
        return {"surface": twin.surface(), "tensions": twin.tensions.copy(), "result": res,
                "servo_positions": twin.servo.encoder_readings(goal, twin.tensions, rng), "force": force,
                "penetration": contact.penetration(twin.x) if contact is not None else 0.0,
                "point": point}

    def step_fingers(self, goals, rngs, obj: GraspObject | None) -> list[dict]:
        """Every finger's servo command (``goals[i]`` (2,) ticks, ``rngs[i]`` its encoder stream): a
        list of :meth:`step_finger` dicts. With ``finger_contact.enabled`` the fingers that touch
        (at the previous step, or after solving them alone) are solved together (:func:`solve_coupled`,
        from their previous state) and each dict has ``finger_force`` (N) and ``finger_penetration``
        (mm, the deepest outer point inside another finger); else exactly :meth:`step_finger` per finger."""
        fc = self.config.finger_contact
        if not fc.enabled:
            return [self.step_finger(i, goals[i], rngs[i], obj) for i in range(self.n_fingers)]
        N, g = self.n_fingers, self.config.grasp
        goals = [np.round(np.asarray(q, dtype=float)) for q in goals]
        targets = [t.servo.tendon_targets(q, t.tensions, t.bends()) + t.preload for t, q in zip(self.twins, goals)]
        objs = [None if obj is None else ObjectContact(t.W_outer, obj.in_finger_frame(p), g.stiffness)
                for t, p in zip(self.twins, self.poses)]
        x_prev = [t.x.copy() for t in self.twins]
        group, alone, results = set(self._touching), set(), [None] * N
        everyone = FingerPairContact(self.twins, self.poses, fc.stiffness, fc.margin)
        for _ in range(fc.max_groups):
            for i in sorted(set(range(N)) - group - alone):
                results[i] = self._solve_alone(i, x_prev[i], targets[i], objs[i])
                alone.add(i)
            if len(group) >= 2:
                G = sorted(group)
                xs, Ts, res, _ = solve_coupled([self.twins[i] for i in G], [self.poses[i] for i in G],
                                               [x_prev[i] for i in G], [targets[i] for i in G], [objs[i] for i in G], fc)
                for i, x, T in zip(G, xs, Ts):
                    self.twins[i].x, self.twins[i].tensions, results[i] = x, T, res
            touching = {i for c in touching_groups(everyone, self._stacked(), range(N)) for i in c}
            if touching <= group:
                break
            group |= touching
            alone -= group
        X = self._stacked()
        self._touching = {i for c in touching_groups(everyone, X, range(N)) for i in c}
        D, F = everyone.penetration(X), everyone.force(X)
        return [{**self._state(i, goals[i], rngs[i], objs[i], results[i]),
                 "finger_force": float(F[i]), "finger_penetration": float(D[i].max())} for i in range(N)]

    def _stacked(self) -> np.ndarray:
        return np.concatenate([t.x for t in self.twins])

    def _solve_alone(self, i: int, x0: np.ndarray, targets: np.ndarray, contact):
        twin = self.twins[i]
        fe, sv = twin.config.fem, twin.config.servo
        res = solve_equilibrium(twin.body, x0, twin.free, twin.cables, targets=targets,
                                cable_stiffness=sv.tendon_stiffness, contacts=[] if contact is None else [contact],
                                tol_force=fe.tol_force, tol_length=fe.tol_length, max_iter=fe.max_iter)
        twin.x, twin.tensions = res.x, res.tensions
        return res


def gripper_record(twin: GripperTwin, states: list[FingerAudioState], n: int, rngs: list[dict], *,
                   excitation: ExcitationConfig | None = None, crosstalk: CrossTalkConfig | None = None,
                   nuisances: bool = True, drive: np.ndarray | None = None) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """Every finger's recording (n_mics, n) and loopback (1, n), float full scale, of one gripper sample.

    ``rngs[i]`` are finger i's acoustic streams (:data:`poe.sim.streams.ACOUSTIC_STREAMS`); the
    drives come from their ``excitation`` streams by the scheme, each at ``acoustics.level``, or
    are ``drive`` (N, n + ir_length) at full level.
    """
    cfg = twin.config
    excitation = cfg.excitation if excitation is None else excitation
    crosstalk = cfg.crosstalk if crosstalk is None else crosstalk
    models = twin.acoustics
    ac = models[0].config
    N, L = twin.n_fingers, int(ac.ir_length)
    if drive is None:
        e = drives(excitation, N, n + L, ac.sr, [r["excitation"] for r in rngs], period=ac.n_clip,
                   white=models[0].excitation) * ac.level
    else:
        e = np.asarray(drive, dtype=np.float64)
        if e.shape != (N, n + L):
            raise ValueError(f"drive: expected shape ({N}, {n + L}), got {e.shape}")
    extra = [None] * N
    if crosstalk.enabled and N > 1:
        h = cross_impulse_responses(models, twin.poses, [s.vertices for s in states], crosstalk,
                                    temperatures=[s.temperature for s in states],
                                    contacts=[s.contact_args for s in states], device=nuisances)
        extra = [sum(AcousticModel.render(e[j], h[(i, j)], n) for j in range(N) if j != i) for i in range(N)]
    ys, refs = [], []
    for i, (am, s) in enumerate(zip(models, states)):
        cp, depth = s.contact_args
        load = float(np.asarray(s.tension, np.float32).astype(np.float64).sum())
        y, ref = am.record(s.vertices, n, rngs[i], temperature=s.temperature, contact_point=cp, contact_depth=depth,
                           servo_load=load, nuisances=nuisances, reference=True, drive=e[i], extra=extra[i])
        ys.append(y)
        refs.append(ref)
    return ys, refs

"""Reader of gripper datasets: a directory of per-finger format-v1 files (data/README.md, "Gripper datasets").

>>> with GripperDataset("data/sim/gripper-<hash>") as g:   # doctest: +SKIP
...     g.n_fingers, len(g), g.finger(0).audio(0).shape, g.poses[1].translation
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ..finger.gripper import MountingPose
from .reader import PoeDataset

__all__ = ["GripperDataset", "MANIFEST", "GRASP_FILE", "SHAPE_CODES", "finger_file", "separate_slots",
           "stack_references"]

MANIFEST = "gripper.json"
GRASP_FILE = "grasp.npz"
#: object shape -> code in ``grasp.npz`` (``object[:, 0]``; NaN: no object)
SHAPE_CODES = {"sphere": 0, "cylinder": 1, "box": 2}


def finger_file(i: int) -> str:
    """File name of finger ``i``'s format-v1 dataset inside a gripper dataset."""
    return f"finger_{int(i)}.h5"


class GripperDataset:
    """N per-finger :class:`PoeDataset` of one gripper recording, same samples in the same order.

    Attributes
    ----------
    n_fingers : int
    poses : list of MountingPose
        Finger frame -> palm frame.
    manifest : dict
        ``gripper.json``.
    objects : (N_samples, 16) float64
        Per sample: shape code, centre (3), rotation (9, row-major), half extents (3); NaN without object.
    interpenetration : (N_samples, N, N) float64 or None
        ``[k, i, j]``: how deep (mm) finger j's envelope is inside finger i's in sample k, when the
        dataset was simulated with ``grasp.report_interpenetration`` (else None).
    finger_contact : (N_samples, N, 2) float64 or None
        With ``finger_contact.enabled`` (else None): ``[k, i, 0]`` the contact force (N) the other
        fingers press on finger i in sample k, ``[k, i, 1]`` the deepest penetration (mm) left there.
    """

    def __init__(self, path):
        self.path = Path(path)
        man = self.path / MANIFEST
        if not man.is_file():
            raise FileNotFoundError(f"{self.path}: no {MANIFEST}; not a gripper dataset")
        self.manifest = json.loads(man.read_text())
        if self.manifest.get("format") != "poe-gripper-1":
            raise ValueError(f"{man}: format is {self.manifest.get('format')!r}, expected 'poe-gripper-1'")
        self.n_fingers = int(self.manifest["n_fingers"])
        self.poses = [MountingPose(np.asarray(p["rotation"], float), np.asarray(p["translation"], float))
                      for p in self.manifest["mounting_poses"]]
        with np.load(self.path / GRASP_FILE) as z:
            self.objects = z["object"]
            self.interpenetration = z["interpenetration"] if "interpenetration" in z.files else None
            self.finger_contact = z["finger_contact"] if "finger_contact" in z.files else None
        self._fingers = [PoeDataset(self.path / f) for f in self.manifest["files"]]
        lengths = {len(d) for d in self._fingers}
        if len(lengths) != 1 or len(self.objects) != len(self._fingers[0]):
            raise ValueError(f"{self.path}: the finger files and {GRASP_FILE} disagree in length "
                             f"({[len(d) for d in self._fingers]}, {len(self.objects)})")

    def __len__(self) -> int:
        return len(self._fingers[0])

    def finger(self, i: int) -> PoeDataset:
        """Finger ``i``'s dataset."""
        if not 0 <= int(i) < self.n_fingers:
            raise ValueError(f"finger: expected an index in [0, {self.n_fingers - 1}], got {i}")
        return self._fingers[int(i)]

    def finger_path(self, i: int) -> Path:
        return self.path / self.manifest["files"][int(i)]

    def mesh_palm(self, i: int, sample: int) -> np.ndarray:
        """Finger ``i``'s ground-truth mesh (n, 3) of ``sample`` in the palm frame."""
        return self.poses[i].to_palm(self.finger(i).mesh_vertices(sample))

    def audio(self, sample: int) -> np.ndarray:
        """The multi-array recording (N * n_mics, n_clip) of ``sample``: finger 0's mics first."""
        return np.concatenate([d.audio(sample) for d in self._fingers])

    def reference(self, sample: int) -> np.ndarray:
        """The N loopback channels (N * r, n_clip) of ``sample``."""
        return np.concatenate([d.reference(sample) for d in self._fingers])

    def close(self) -> None:
        for d in self._fingers:
            d.close()

    def __enter__(self) -> "GripperDataset":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _edited_copy(src: Path, dst: Path, edit) -> Path:
    """Copy ``src`` to ``dst`` with ``edit(h5py.File)`` applied to the copy (written beside, then
    renamed: a crash leaves no half-edited ``dst``); returns ``dst``."""
    import shutil

    import h5py

    tmp = dst.with_name(dst.name + ".tmp")
    shutil.copyfile(src, tmp)
    with h5py.File(tmp, "a") as f:
        edit(f)
    tmp.replace(dst)
    return dst


def separate_slots(src, dst, *, finger: int, n_fingers: int, guard: int) -> Path:
    """Copy of finger ``finger``'s file ``src`` with its clips, references and background gated to its
    time slot (``excitation.scheme = slots``, :func:`poe.audio.excitation.gate_slot`); returns ``dst``."""
    from ..audio.excitation import gate_slot

    def gate(f):
        n_clip = f["samples/audio"].shape[-1]
        for key in ("samples/audio", "samples/reference", "audio/background", "audio/background_reference"):
            if key in f:
                f[key][...] = gate_slot(f[key][...], n_clip, finger, n_fingers, guard)

    return _edited_copy(Path(src), Path(dst), gate)


def stack_references(gripper_dir, dst, *, finger: int) -> Path:
    """Copy of finger ``finger``'s file of gripper dataset ``gripper_dir`` whose ``samples/reference``
    and ``audio/background_reference`` hold every finger's loopback, its own first, then the others in
    order: (N * r, n) per sample, for the multiple-input transfer (``features.other_drives = N - 1``,
    docs/gripper.md "Separation"); returns ``dst``."""
    import h5py

    src = Path(gripper_dir)
    man = json.loads((src / MANIFEST).read_text())
    files = [src / f for f in man["files"]]
    n = len(files)
    if not 0 <= int(finger) < n:
        raise ValueError(f"finger: expected an index in [0, {n - 1}], got {finger}")
    order = [int(finger)] + [j for j in range(n) if j != int(finger)]

    def stack(f):
        for key in ("samples/reference", "audio/background_reference"):
            parts = []
            for j in order:
                with h5py.File(files[j], "r") as g:
                    if key not in g:
                        raise ValueError(f"{files[j]}: no {key!r}; the multiple-input transfer needs every "
                                         "finger's loopback")
                    parts.append(g[key][...])
            old = f[key]
            opts = {"compression": old.compression, "compression_opts": old.compression_opts}
            del f[key]
            f.create_dataset(key, data=np.concatenate(parts, axis=-2), **opts)

    return _edited_copy(files[int(finger)], Path(dst), stack)

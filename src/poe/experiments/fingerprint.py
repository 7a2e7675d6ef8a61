"""What a result was made from: the dataset's content hash and the software environment (issue 23 §2)."""

from __future__ import annotations

import logging
import os

logger = logging.getLogger(__name__)

__all__ = ["content_hash", "environment", "fingerprint", "fingerprint_markdown", "check_expected_hash"]

#: Root attributes that say when or by what a file was written, not what it holds.
VOLATILE_ATTRS = ("created", "poe_version")
#: Keys of the root's ``user_attrs`` JSON that say by what code a file was written (left out likewise).
VOLATILE_USER_ATTRS = ("twin_source",)


def content_hash(path) -> str:
    """sha256 (hex) of what a format-v1 file holds: every dataset's name, dtype, shape and values and
    every attribute (in name order), without :data:`VOLATILE_ATTRS` of the root and
    :data:`VOLATILE_USER_ATTRS` of its ``user_attrs``. Two files with the
    same arrays have the same hash whatever their HDF5 layout, timestamps or writing time."""
    import hashlib

    import h5py
    import numpy as np

    h = hashlib.sha256()

    def attrs(obj, root=False):
        for k in sorted(obj.attrs):
            if not (root and k in VOLATILE_ATTRS):
                value = obj.attrs[k]
                if root and k == "user_attrs":
                    value = _without_volatile_user_attrs(value)
                h.update(f"@{k}=".encode() + np.asarray(value).tobytes() + b"\0")

    with h5py.File(path, "r") as f:
        attrs(f, root=True)
        names = []
        f.visit(names.append)
        for name in sorted(names):
            obj = f[name]
            h.update(name.encode() + b"\0")
            attrs(obj)
            if isinstance(obj, h5py.Dataset):
                data = obj[()]
                h.update(f"{data.dtype.str}{data.shape}".encode())
                h.update(np.ascontiguousarray(data).tobytes() if data.dtype.kind != "O" else repr(data.tolist()).encode())
    return h.hexdigest()


def _without_volatile_user_attrs(value):
    """The ``user_attrs`` JSON without :data:`VOLATILE_USER_ATTRS` (re-serialised only when one is there,
    so files written before them hash as they did)."""
    import json

    d = json.loads(value)
    if not isinstance(d, dict) or not any(k in d for k in VOLATILE_USER_ATTRS):
        return value
    return json.dumps({k: v for k, v in d.items() if k not in VOLATILE_USER_ATTRS}, default=str)


def environment() -> dict:
    """poe, numpy, scipy and torch versions and the thread counts this process computes with."""
    import numpy
    import scipy

    import poe

    env = {"poe": poe.__version__, "numpy": numpy.__version__, "scipy": scipy.__version__, "torch": None,
           "torch_threads": None, "cpu_count": os.cpu_count(),
           **{k: os.environ.get(k) for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")}}
    try:
        import torch
    except ImportError:  # pragma: no cover - torch is a core dependency
        return env
    env["torch"], env["torch_threads"] = torch.__version__, torch.get_num_threads()
    return env


def fingerprint(content_sha256: str | None) -> dict:
    """``{"dataset_content_sha256": ..., "environment": environment()}`` for ``results.json``."""
    return {"dataset_content_sha256": content_sha256, "environment": environment()}


def fingerprint_markdown(fp: dict) -> str:
    """One line for ``table.md`` naming the dataset's content hash and the environment."""
    e = fp["environment"]
    threads = ", ".join(f"{k}={e[k]}" for k in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
                        if e.get(k) is not None) or "thread variables unset"
    sha = fp["dataset_content_sha256"]
    data = f"dataset content sha256 `{sha}`" if sha else "datasets named in results.json (no one dataset)"
    return (f"Made from {data} with poe {e['poe']}, numpy {e['numpy']}, scipy {e['scipy']}, "
            f"torch {e['torch']} ({e['torch_threads']} torch threads, {e['cpu_count']} CPUs, {threads}).")


def check_expected_hash(expected: str | None, actual: str, config_name: str) -> bool:
    """Log one WARNING when ``expected`` is set and differs from ``actual``; returns whether they match."""
    if not expected or expected == actual:
        return True
    logger.warning("dataset content sha256 %s is not the expected %s (data.expected_content_hash of %s): this "
                   "table will not match the README's", actual[:16], expected[:16], config_name)
    return False

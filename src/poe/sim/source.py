"""What twin code made a dataset: a hash of the source the simulator runs.

A cached twin dataset is reused only when its config *and* this hash match: the config hash alone
let a file simulated by older twin code stand in for what this code simulates (the README's Table I
of 2026-12-18 came from such a file: neither the code of that release nor this one reproduces its
content hash).
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
import logging
from pathlib import Path

logger = logging.getLogger(__name__)

__all__ = ["TWIN_PACKAGES", "TWIN_MODULES", "twin_source_hash", "made_by_this_code"]

#: The poe packages the simulator imports (its own and the core it builds on).
TWIN_PACKAGES = ("sim", "finger", "data", "audio")
#: The top-level poe modules it imports.
TWIN_MODULES = ("__init__.py", "config.py", "validation.py", "parallel.py", "_optional.py", "naming.py")


@lru_cache(maxsize=1)
def twin_source_hash() -> str:
    """sha256 (hex) over poe's version and the source of :data:`TWIN_PACKAGES` and :data:`TWIN_MODULES`.

    Any edit of those files, comments included, changes it (and so re-simulates a cached dataset):
    only what the source cannot change is left out.
    """
    import poe

    root = Path(poe.__file__).resolve().parent
    h = hashlib.sha256(poe.__version__.encode() + b"\0")
    files = [root / m for m in TWIN_MODULES if (root / m).is_file()]
    for pkg in TWIN_PACKAGES:
        files += sorted((root / pkg).rglob("*.py"))
    for p in files:
        h.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes() + b"\0")
    return h.hexdigest()


def made_by_this_code(recorded, what) -> bool:
    """Whether a cached file's recorded ``twin_source`` is :func:`twin_source_hash` (a warning naming
    ``what`` when it is not: the caller simulates it again)."""
    if recorded == twin_source_hash():
        return True
    logger.warning("%s was simulated by other twin code (twin source %s, this code %s): simulating it again",
                   what, str(recorded)[:12] if recorded else "not recorded", twin_source_hash()[:12])
    return False

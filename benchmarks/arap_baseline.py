"""The ``--baseline`` option of ``benchmarks/arap.py``: an older ``poe.arap`` package (a folder
with a copy of it, or a git revision of this repository) imported beside the current one."""

from __future__ import annotations

__all__ = ["baseline_folder", "load_baseline"]


def baseline_folder(spec):
    """``spec`` as a folder holding an older copy of the ``poe.arap`` package: a folder as given,
    or else a git revision of this repository (e.g. ``main`` or a commit), whose
    ``src/poe/arap/*.py`` are written into a temporary folder (kept for the child processes)."""
    import subprocess
    import tempfile
    from pathlib import Path

    if not spec or Path(spec).is_dir():
        return spec
    repo = Path(__file__).resolve().parents[1]
    names = subprocess.run(["git", "ls-tree", "--name-only", f"{spec}:src/poe/arap"], cwd=repo, check=True,
                           capture_output=True, text=True).stdout.split()
    folder = Path(tempfile.mkdtemp(prefix="arap_baseline_"))
    for name in names:
        if name.endswith(".py"):
            text = subprocess.run(["git", "show", f"{spec}:src/poe/arap/{name}"], cwd=repo, check=True,
                                  capture_output=True, text=True).stdout
            (folder / name).write_text(text)
    return str(folder)


def load_baseline(path):
    """An older copy of the ``poe.arap`` package in the folder ``path`` (see :func:`baseline_folder`),
    imported as ``arap_baseline``; or None."""
    import importlib.util
    import sys
    from pathlib import Path

    if not path:
        return None
    spec = importlib.util.spec_from_file_location("arap_baseline", Path(path) / "__init__.py",
                                                  submodule_search_locations=[str(path)])
    mod = importlib.util.module_from_spec(spec)
    sys.modules["arap_baseline"] = mod
    spec.loader.exec_module(mod)
    return mod

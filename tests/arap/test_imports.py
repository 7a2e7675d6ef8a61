"""poe.arap is a standalone library: importing it pulls in no poe module and no optional package."""

from __future__ import annotations

import subprocess
import sys


def test_import_is_light():
    code = (
        "import sys, poe.arap\n"
        "bad = [m for m in sys.modules if m.split('.')[0] in ('torch', 'open3d', 'igl', 'sksparse', 'trimesh')]\n"
        "bad += [m for m in sys.modules if m.startswith('poe.') and not m.startswith('poe.arap')]\n"
        "print(bad)\n"
        "raise SystemExit(1 if bad else 0)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stdout + out.stderr

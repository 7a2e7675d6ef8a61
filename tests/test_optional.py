import os
import subprocess
import sys
import textwrap

import pytest

from poe._optional import install_hint, require_package

BLOCKED = ("open3d", "sounddevice", "dynamixel_sdk", "gmsh", "ray", "igl", "felupe", "serial")


def test_core_imports_and_runs_without_the_extras(tmp_path):
    code = textwrap.dedent(f"""
        import sys
        for name in {BLOCKED!r}:
            sys.modules[name] = None          # any import of them raises ImportError
        import poe, poe.arap, poe.audio, poe.eval, poe.finger, poe.data, poe.config
        import poe.sim, poe.hardware          # the packages themselves import nothing optional
        from poe.finger import default_finger
        f = default_finger()
        r = poe.arap.deform(f.envelope.vertices, f.envelope.faces, f.envelope.base_ids, f.envelope.vertices[f.envelope.base_ids])
        assert r.converged
        try:
            f.volume_mesh()
        except ImportError as exc:
            assert "pip install 'poe[sim]'" in str(exc), exc
        else:
            raise SystemExit("volume_mesh worked without gmsh")
        print("ok")
    """)
    env = {**os.environ, "POE_CACHE_DIR": str(tmp_path)}  # no cached volume mesh to fall back on
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0 and proc.stdout.strip() == "ok", proc.stderr


def test_require_package_names_the_extra_and_the_debian_package():
    with pytest.raises(ImportError, match=r"required for audio.*pip install 'poe\[hardware\]'.*libportaudio2"):
        _missing("sounddevice")
    assert "libusb-1.0-0" in install_hint("open3d") and "poe[sim]" in install_hint("open3d")
    assert require_package("json").__name__ == "json"


def _missing(module):
    saved = sys.modules.get(module, "absent")
    sys.modules[module] = None
    try:
        return require_package(module, purpose="audio")
    finally:
        if saved == "absent":
            del sys.modules[module]
        else:
            sys.modules[module] = saved

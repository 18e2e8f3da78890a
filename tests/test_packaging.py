"""Packaging: kernels/ is shrinkwarp.kernels and nothing else; import shrinkwarp stays light."""

import json
import subprocess
import sys

SCRIPT = """
import json, sys
import shrinkwarp
light = sorted(m for m in ("warp", "h5py", "matplotlib", "scipy") if m in sys.modules)
import shrinkwarp.cli, shrinkwarp.run, shrinkwarp.solver, shrinkwarp.model, shrinkwarp.plotting, shrinkwarp.io
import warp._src.context as context
mods = sorted(k for k in context.user_modules if not k.startswith("warp."))
print(json.dumps({"light": light, "modules": mods, "top_kernels": "kernels" in sys.modules}))
"""


def _probe():
    out = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, check=True, cwd="/")
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_warp_modules_are_namespaced():
    probe = _probe()
    assert probe["modules"], "no Warp module was registered"
    assert all(name.startswith("shrinkwarp.") for name in probe["modules"]), probe["modules"]
    assert not probe["top_kernels"], "a top-level 'kernels' module was imported"


def test_import_is_light():
    assert _probe()["light"] == []


def test_every_subpackage_is_installed():
    """pyproject lists packages explicitly (kernels/ is mapped); a new subpackage must be added there."""
    import tomllib
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    listed = set(tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    found = {".".join(p.parent.relative_to(root).parts) for p in (root / "shrinkwarp").rglob("__init__.py")}
    found.add("shrinkwarp.kernels")
    assert found == listed

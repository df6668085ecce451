"""Import boundaries: hal is the leaf the backends and the controller build on, and the
learner loads none of the heavy runtime (bus, simulator, camera library).

Each is checked twice where it can be: statically (every ``import`` in the source, at
any depth, with ast) and in a fresh interpreter (what importing really loads).
"""

from __future__ import annotations

import ast
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import statement in ``path``, nested ones included."""
    out: list[tuple[int, str]] = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
        elif isinstance(node, ast.ImportFrom) and node.level > 0:
            out.append((node.lineno, "." * node.level + (node.module or "")))
    return out


def _modules(package: str) -> list[str]:
    names = []
    for f in sorted((ROOT / package).rglob("*.py")):
        parts = list(f.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        names.append(".".join(parts))
    return names


def _loaded_after_import(modules: list[str]) -> set[str]:
    """Top-level names in sys.modules after a fresh interpreter imports ``modules``."""
    code = (
        "import importlib, json, sys\n"
        f"for m in {modules!r}: importlib.import_module(m)\n"
        "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))\n"
    )
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    res = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True, timeout=120
    )
    assert res.returncode == 0, res.stderr
    return set(json.loads(res.stdout.strip().splitlines()[-1]))


def test_nothing_under_hal_imports_sim_backend_or_controller() -> None:
    files = sorted((ROOT / "hal").rglob("*.py"))
    assert len(files) > 10
    bad = [
        f"{f.relative_to(ROOT)}:{line}: {mod}"
        for f in files
        for line, mod in _imports(f)
        if mod.split(".")[0] in ("sim_backend", "controller", "tests") or mod.startswith("..")
    ]
    assert not bad, "hal must not import its backends or its users:\n" + "\n".join(bad)


def test_importing_every_hal_module_loads_no_simulator_controller_or_bus() -> None:
    modules = _modules("hal")
    assert "hal.can.hardware" in modules and "hal.registry" in modules
    loaded = _loaded_after_import(modules)
    assert "hal" in loaded
    assert not loaded & {"sim_backend", "controller", "pybullet", "zenoh", "tests"}


def test_importing_controller_learning_loads_no_bus_simulator_or_opencv() -> None:
    loaded = _loaded_after_import(["controller.learning"])
    assert "controller" in loaded and "numpy" in loaded  # it did import
    assert not loaded & {"zenoh", "pybullet", "cv2"}, sorted(loaded & {"zenoh", "pybullet", "cv2"})


def test_no_production_module_imports_the_tests() -> None:
    bad = [
        f"{f.relative_to(ROOT)}:{line}: {mod}"
        for pkg in ("hal", "sim_backend", "controller")
        for f in sorted((ROOT / pkg).rglob("*.py"))
        for line, mod in _imports(f)
        if mod.split(".")[0] == "tests"
    ]
    assert not bad, "\n".join(bad)

"""The core never imports a physics engine: every gkb module imports with them blocked."""

import subprocess
import sys
import textwrap
from pathlib import Path

import gkb

BLOCKED = ["pybullet", "pybullet_data", "mujoco", "dartpy", "dart", "coacd"]


def test_every_core_module_imports_without_the_simulators():
    root = Path(gkb.__file__).parent
    modules = sorted(
        "gkb." + ".".join(p.relative_to(root).with_suffix("").parts)
        for p in root.rglob("*.py")
        if p.name not in ("__init__.py", "__main__.py") and "conf" not in p.parts and "assets" not in p.parts
    )
    code = textwrap.dedent(f"""
        import importlib, importlib.abc, sys
        BLOCKED = {BLOCKED!r}
        class Block(importlib.abc.MetaPathFinder):
            def find_spec(self, name, path=None, target=None):
                if name.split('.')[0] in BLOCKED:
                    raise ImportError(f'blocked: {{name}}')
        sys.meta_path.insert(0, Block())
        import gkb
        for m in {modules!r}:
            importlib.import_module(m)
        leaked = [m for m in sys.modules if m.split('.')[0] in BLOCKED]
        assert not leaked, leaked
        print(len({modules!r}))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip()) == len(modules) > 10

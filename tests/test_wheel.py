"""gkb works from a non-editable install: build the wheel, install it in a fresh venv, run it."""

import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_wheel_installs_and_runs_help(tmp_path):
    wheels = tmp_path / "wheels"
    subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)],
                   check=True, capture_output=True)
    (wheel,) = wheels.glob("gkb-*.whl")
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    r = subprocess.run([str(py), "-m", "pip", "install", "-q", str(wheel)], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    run_dir = tmp_path / "elsewhere"
    run_dir.mkdir()
    r = subprocess.run([str(env_dir / "bin" / "gkb"), "--help"], cwd=run_dir, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert "task" in r.stdout and "object" in r.stdout
    # the configs and the hand's models ship inside the package
    r = subprocess.run([str(py), "-c", "import gkb.resources as r; print(r.conf_dir()); print(r.hand_asset('barrett','mjcf'))"],
                       cwd=run_dir, capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert all(str(env_dir) in line for line in r.stdout.split())

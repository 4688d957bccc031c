"""Running the ``gkb`` command in a test, and checking its one-line errors."""

from __future__ import annotations

import subprocess
import sys


def gkb(*args, cwd, timeout: float = 300):
    """``python -m gkb ARGS`` in ``cwd``, output captured."""
    return subprocess.run([sys.executable, "-m", "gkb", *args], cwd=cwd, capture_output=True, text=True,
                          timeout=timeout)


def one_line_error(r, needle: str) -> None:
    """The run failed with exit code 2 and one stderr line naming ``needle``, no traceback."""
    lines = [l for l in r.stderr.strip().splitlines() if l.strip()]
    assert r.returncode == 2, (r.stdout, r.stderr)
    assert len(lines) == 1 and needle in lines[0] and "Traceback" not in r.stderr, r.stderr

"""The README's Python API example runs as printed."""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_python_api_example_runs(tmp_path):
    text = README.read_text(encoding="utf-8")
    at = text.index("The Python API:")
    code = re.search(r"```python\n(.*?)```", text[at:], re.S).group(1)
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert r.returncode == 0, r.stderr[-3000:]
    assert re.search(r"epsilon 0\.\d+, held True, moved \d+\.\d mm settling", r.stdout), r.stdout

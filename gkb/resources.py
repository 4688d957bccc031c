"""Where gkb's shipped files are: the Hydra configs and the assets (hand models, meshes).

In a source checkout (or an editable install) they are the repository's top-level
``conf/`` and ``assets/``; in an installed wheel they ship inside the package as
``gkb/conf`` and ``gkb/assets``.
"""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _find(name: str) -> Path:
    for candidate in (_PKG / name, _PKG.parent / name):
        if candidate.is_dir():
            return candidate
    raise FileNotFoundError(f"gkb's '{name}' directory is missing next to {_PKG}: the installation is broken")


def conf_dir() -> Path:
    """The directory of gkb's Hydra configs."""
    return _find("conf")


def assets_dir() -> Path:
    """The directory of gkb's assets."""
    return _find("assets")


def hand_asset(hand: str, kind: str) -> Path:
    """The generated model file of a hand: ``kind`` is 'urdf' or 'mjcf'."""
    ext = {"urdf": "urdf", "mjcf": "xml"}[kind]
    path = assets_dir() / "hands" / hand / f"{hand}.{ext}"
    if not path.is_file():
        raise FileNotFoundError(f"no {kind} model of hand '{hand}' at {path}")
    return path

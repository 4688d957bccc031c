"""Where gkb's shipped files are: the Hydra configs and the assets (hand models, meshes).

In a source checkout (or an editable install) they are the repository's top-level
``conf/`` and ``assets/``; in an installed wheel they ship inside the package as
``gkb/conf`` and ``gkb/assets``.

A config refers to a shipped asset by an ``assets://`` path relative to the assets
directory (``mesh: assets://objects/novel/mug.obj``), which :func:`resolve_path` turns into
a file path wherever gkb is installed.
"""

from __future__ import annotations

import os
from pathlib import Path

#: The prefix of a path relative to gkb's assets directory.
ASSET_SCHEME = "assets://"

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


def resolve_path(path: str | os.PathLike) -> str:
    """A file path for ``path``: ``assets://REL`` is ``REL`` in :func:`assets_dir`; any other
    path is returned as it is, with ``~`` expanded.

    Raises:
        FileNotFoundError: an ``assets://`` path that is empty or leaves the assets directory.
    """
    text = os.fspath(path)
    if not text.startswith(ASSET_SCHEME):
        return os.path.expanduser(text)
    rel = text[len(ASSET_SCHEME):].lstrip("/")
    root = assets_dir()
    resolved = (root / rel).resolve()
    if root.resolve() not in resolved.parents:  # empty, the directory itself, or outside it
        raise FileNotFoundError(f"'{text}' does not name a file in gkb's assets ({root})")
    return str(resolved)

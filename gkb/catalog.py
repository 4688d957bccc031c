"""Objects by description: primitives and mesh files made ready for the engines.

An object is described by an :class:`ObjectSpec` (the ``object`` group of the Hydra config):
a primitive shape (box, cylinder) with its dimensions, or a mesh file; its weight and
material; optionally its centre of mass and a scale. :func:`build_object` makes the
:class:`~gkb.objects.GraspObject` and its convex pieces (CoACD, cached on disk).

One rule, for every place that builds an object from a spec (the ``execute`` and ``grasp``
tasks, the main job's novel set; training files imply ``shape: mesh`` from ``mesh`` alike,
:func:`gkb.train.training_specs`): **a spec with a mesh path is a mesh object.** Its ``shape`` may then be left out or be ``mesh``; the ``box`` every spec has by
default (``ObjectSpec.shape``, ``conf/object/box.yaml``) gives way to the mesh, and so does
an explicit other primitive (``cylinder``, ``mug``: the mesh wins, with a warning that the
shape and its dimensions are ignored). :func:`spec_from_mapping` and :func:`build_object`
apply it (:func:`mesh_rule`); a mesh path relative to a file (a novel set) is taken from
that file's folder when ``base_dir`` is given.
"""

from __future__ import annotations

import dataclasses
import math
import logging
import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from gkb.errors import ConfigError
from gkb.hand import HandModel

log = logging.getLogger(__name__)


@dataclass
class ObjectSpec:
    """What object to grasp. ``shape`` is 'box', 'cylinder', 'mug' (pybullet_data's) or 'mesh'."""

    name: str | None = None  # None: the mesh file's name, else the shape's ('box', 'cylinder', 'mug')
    shape: str = "box"
    extents: list[float] = field(default_factory=lambda: [0.06, 0.06, 0.15])  # box, m
    radius: float = 0.03  # cylinder, m
    height: float = 0.15  # cylinder, m
    mesh: str | None = None  # a mesh file any format trimesh reads; given, the object is a mesh (whatever shape says); assets://REL: a shipped one
    scale: float = 1.0
    weight: float | None = None  # kg; None: density x volume
    material: str = "wood"
    com: list[float] | None = None  # centre of mass in the object frame, m


SHAPES = ("box", "cylinder", "mug", "mesh")


def mesh_rule(shape: str | None, mesh, name: str | None = None) -> str | None:
    """The shape of a spec with ``shape`` and ``mesh``: 'mesh' whenever a mesh path is given
    (the module docstring's rule), else ``shape``. An explicit primitive other than the
    default box is overridden with a warning."""
    if not mesh:
        return shape
    if shape not in (None, "", "mesh", "box") and shape in SHAPES:
        log.warning("object '%s': shape '%s' ignored: a spec with a mesh (%s) is a mesh object",
                    name or Path(str(mesh)).stem, shape, mesh)
    return "mesh"


def _mesh_path(mesh, base_dir) -> str:
    """``mesh`` as a path: ``~`` expanded, relative to ``base_dir`` when given (``assets://``
    paths are left as they are)."""
    from gkb.resources import ASSET_SCHEME

    text = str(mesh)
    if base_dir is None or text.startswith(ASSET_SCHEME):
        return text
    p = Path(os.path.expanduser(text))
    return str(p if p.is_absolute() else Path(base_dir) / p)


def check_entry(index: int, entry, keys, error) -> str | None:
    """The checks every list of objects in a file shares (a training set, a novel set): the
    entry is a mapping, its name (if given) a non-empty text, its keys among ``keys``.
    ``error(index, name, problem)`` makes the one-line error naming the entry. Returns the
    entry's name (None when not given)."""
    if not isinstance(entry, Mapping):
        raise error(index, None, f"must be a mapping of {', '.join(keys)}, not {entry!r}")
    name = entry.get("name")
    if name is not None and (not isinstance(name, str) or not name.strip()):
        raise error(index, None, f"name must be a non-empty text, got {name!r}")
    unknown = sorted(set(entry) - set(keys))
    if unknown:
        raise error(index, name, f"unknown keys {unknown}; known: {', '.join(keys)}")
    return name


def spec_from_mapping(m: dict[str, Any] | ObjectSpec, *, base_dir: str | os.PathLike | None = None) -> ObjectSpec:
    """The :class:`ObjectSpec` of a mapping (a config group, an entry of a file).

    A mapping with a ``mesh`` is a mesh object (:func:`mesh_rule`), named after the file
    unless it has a ``name``; ``base_dir``: the folder relative mesh paths are taken from
    (a novel set's file's; default: left as they are, i.e. the working directory)."""
    if isinstance(m, ObjectSpec):
        return _apply_rule(m, base_dir)
    if not isinstance(m, Mapping):
        raise ConfigError(f"object: must be a mapping of {', '.join(ObjectSpec.__dataclass_fields__)}, not {m!r}")
    known = set(ObjectSpec.__dataclass_fields__)
    unknown = set(m) - known
    if unknown:
        raise ConfigError(f"object: unknown keys {sorted(unknown)}; known: {', '.join(sorted(known))}")
    d = dict(m)
    if d.get("mesh"):
        d.setdefault("name", None)  # the file's name, not the default box's
        d["mesh"] = _mesh_path(d["mesh"], base_dir)
        d["shape"] = mesh_rule(d.get("shape"), d["mesh"], d.get("name"))
    return ObjectSpec(**d)


def _apply_rule(spec: ObjectSpec, base_dir=None) -> ObjectSpec:
    if not spec.mesh:
        return spec
    mesh = _mesh_path(spec.mesh, base_dir)
    shape = mesh_rule(spec.shape, mesh, spec.name)
    if shape == spec.shape and mesh == spec.mesh:
        return spec
    return dataclasses.replace(spec, shape=shape, mesh=mesh)


def _within_reach(name, what: str, length: float) -> None:
    """A primitive has no units to get wrong: one longer than any object gkb takes is a typo."""
    from gkb.objects import MAX_LENGTH

    if not length <= MAX_LENGTH:
        raise ConfigError(f"object '{name}': its {what} make it {length:.6g} m long, more than the {MAX_LENGTH:g} m "
                          "of the longest object gkb takes")


def build_object(spec: ObjectSpec | dict, hand: HandModel, *, decompose: bool = True,
                 cache_dir: str | os.PathLike | None = None):
    """The :class:`~gkb.objects.GraspObject` a spec describes, with its convex pieces."""
    from gkb import objects
    from gkb.decompose import decompose as convex_pieces
    from gkb.resources import resolve_path

    spec = spec_from_mapping(spec)
    if not spec.name:  # named after its mesh file, else its shape (a cylinder is not 'box')
        spec = dataclasses.replace(spec, name=Path(str(spec.mesh)).stem if spec.mesh else str(spec.shape))
    if spec.shape not in SHAPES:
        raise ConfigError(f"object '{spec.name}': unknown shape '{spec.shape}'; known: {', '.join(SHAPES)}")
    if spec.shape == "box":
        try:
            source = objects.box_mesh(spec.extents)
        except ConfigError as exc:
            raise ConfigError(f"object '{spec.name}': {exc}") from None
        _within_reach(spec.name, "extents", max(source.extents))
    elif spec.shape == "cylinder":
        try:  # before the mesh is made (trimesh warns on such numbers); cylinder_mesh checks the rest
            length = max(2.0 * float(spec.radius), float(spec.height))
        except (TypeError, ValueError):
            length = 0.0
        if math.isfinite(length):
            _within_reach(spec.name, "radius and height", length)
        source = objects.cylinder_mesh(spec.radius, spec.height)
    elif spec.shape == "mug":
        source = objects.mug_mesh_path()
    else:
        if not spec.mesh:
            raise ConfigError(f"object '{spec.name}': shape 'mesh' needs object.mesh=PATH")
        try:
            source = resolve_path(str(spec.mesh))
        except FileNotFoundError as exc:
            raise ConfigError(f"object '{spec.name}': {exc}") from None
    obj = objects.make_object(source, name=spec.name, weight=spec.weight, material=spec.material, com=spec.com,
                              scale=spec.scale, max_volume=hand.max_graspable_volume)
    if decompose:
        obj.pieces = convex_pieces(obj.mesh, cache_dir=cache_dir, name=obj.name)
    return obj

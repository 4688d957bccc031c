"""Objects by description: primitives and mesh files made ready for the engines.

An object is described by an :class:`ObjectSpec` (the ``object`` group of the Hydra config):
a primitive shape (box, cylinder) with its dimensions, or a mesh file; its weight and
material; optionally its centre of mass and a scale. :func:`build_object` makes the
:class:`~gkb.objects.GraspObject` and its convex pieces (CoACD, cached on disk).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from typing import Any

from gkb.errors import ConfigError
from gkb.hand import HandModel


@dataclass
class ObjectSpec:
    """What object to grasp. ``shape`` is 'box', 'cylinder', 'mug' (pybullet_data's) or 'mesh'."""

    name: str | None = "box"  # None: the mesh file's name
    shape: str = "box"
    extents: list[float] = field(default_factory=lambda: [0.06, 0.06, 0.15])  # box, m
    radius: float = 0.03  # cylinder, m
    height: float = 0.15  # cylinder, m
    mesh: str | None = None  # a mesh file any format trimesh reads, for shape 'mesh'; assets://REL: a shipped one
    scale: float = 1.0
    weight: float | None = None  # kg; None: density x volume
    material: str = "wood"
    com: list[float] | None = None  # centre of mass in the object frame, m


SHAPES = ("box", "cylinder", "mug", "mesh")


def spec_from_mapping(m: dict[str, Any] | ObjectSpec) -> ObjectSpec:
    if isinstance(m, ObjectSpec):
        return m
    known = set(ObjectSpec.__dataclass_fields__)
    unknown = set(m) - known
    if unknown:
        raise ConfigError(f"object: unknown keys {sorted(unknown)}; known: {', '.join(sorted(known))}")
    return ObjectSpec(**{k: v for k, v in m.items()})


def build_object(spec: ObjectSpec | dict, hand: HandModel, *, decompose: bool = True,
                 cache_dir: str | os.PathLike | None = None):
    """The :class:`~gkb.objects.GraspObject` a spec describes, with its convex pieces."""
    from gkb import objects
    from gkb.decompose import decompose as convex_pieces
    from gkb.resources import resolve_path

    spec = spec_from_mapping(spec)
    if spec.shape not in SHAPES:
        raise ConfigError(f"object '{spec.name}': unknown shape '{spec.shape}'; known: {', '.join(SHAPES)}")
    if spec.shape == "box":
        try:
            source = objects.box_mesh(spec.extents)
        except ConfigError as exc:
            raise ConfigError(f"object '{spec.name}': {exc}") from None
    elif spec.shape == "cylinder":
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
    obj = objects.make_object(source, name=spec.name or None, weight=spec.weight, material=spec.material, com=spec.com,
                              scale=spec.scale, max_volume=hand.max_graspable_volume)
    if decompose:
        obj.pieces = convex_pieces(obj.mesh, cache_dir=cache_dir, name=obj.name)
    return obj

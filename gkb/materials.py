"""Materials of grasped objects: friction against the hand's finger pads, and density.

gkb's hands have rubber-coated finger pads, so a material's ``friction`` is the Coulomb
(static) coefficient of *that material against rubber*, not against itself. The grasp
quality metric builds its friction cones from it, and the physics engines use it as the
contact friction.

Where the numbers come from
---------------------------
GraspIt!'s material table (``material.cpp``, quoting the CRC handbook where it can and
guessing elsewhere) gives static coefficients of, among others: plastic-plastic 0.3,
plastic-wood 0.4, wood-wood 0.4, metal-metal 0.2, glass-glass 0.2, and rubber on any solid
1.0 (glass, metal, wood, plastic alike; "rubber on solids: 1-4"), rubber-rubber 2.0.

Taking GraspIt's 1.0 for every material against the pads would be optimistic and would not
tell the materials apart: it is the low end of clean, dry, soft rubber on a clean surface,
whereas a pad's coating is thin and fairly hard, and real surfaces are dusty, greasy or
polished. gkb would rather reject a grasp in planning that would have held than keep one that
slips, so it takes about half of GraspIt's rubber values and orders the materials by how
rough and how soft their surface is:

========== ======== ============ ====================================================
material   friction density      why
========== ======== ============ ====================================================
wood       0.6      700 kg/m^3   unfinished wood is rough and porous; density of
                                 common hardwoods (pine ~500, oak ~750)
cardboard  0.6      700 kg/m^3   fibrous and rough like wood; density of solid
                                 paperboard (a hollow box needs its weight given)
plastic    0.5      1050 kg/m^3  smooth moulded polymer; ABS ~1050 (PP ~900, PET ~1380)
metal      0.5      7850 kg/m^3  smooth, hard; steel (aluminium would be 2700)
ceramic    0.45     2400 kg/m^3  glazed: between metal and glass; porcelain/stoneware
glass      0.4      2500 kg/m^3  the smoothest and hardest; soda-lime glass
rubber     1.0      1100 kg/m^3  rubber on rubber: half of GraspIt's 2.0; natural
                                 rubber ~930, synthetic rubbers 1100-1500
========== ======== ============ ====================================================

These are engineering choices within the measured ranges, not measurements of a particular
hand: change them here, in one place, when a hand's pads are measured.

A density times a mesh's volume gives the weight of a *solid* object; for a hollow one
(a bottle, a box) give the weight instead.
"""

from __future__ import annotations

from dataclasses import dataclass

from gkb.errors import MaterialError

__all__ = ["MATERIALS", "Material", "get_material", "material_names"]


@dataclass(frozen=True)
class Material:
    """A material of a grasped object.

    Attributes:
        name: lower-case name, the key of :data:`MATERIALS`.
        friction: static Coulomb coefficient against the hand's rubber-coated finger pads.
        density: kg/m^3, for objects whose weight is not given.
        note: where the values come from.
    """

    name: str
    friction: float
    density: float
    note: str = ""

    def __post_init__(self) -> None:
        if not (self.friction >= 0.0 and self.friction < float("inf")):
            raise MaterialError(f"material '{self.name}': friction must be >= 0, not {self.friction}")
        if not (self.density > 0.0 and self.density < float("inf")):
            raise MaterialError(f"material '{self.name}': density must be > 0, not {self.density}")


#: The material table, by lower-case name (see the module docstring for the reasons).
MATERIALS: dict[str, Material] = {
    m.name: m
    for m in (
        Material("wood", 0.6, 700.0, "rough, porous; pine ~500, oak ~750 kg/m^3"),
        Material("cardboard", 0.6, 700.0, "fibrous; solid paperboard density"),
        Material("plastic", 0.5, 1050.0, "moulded polymer; ABS density"),
        Material("metal", 0.5, 7850.0, "smooth, hard; steel density"),
        Material("ceramic", 0.45, 2400.0, "glazed; porcelain/stoneware density"),
        Material("glass", 0.4, 2500.0, "smoothest; soda-lime glass density"),
        Material("rubber", 1.0, 1100.0, "rubber on rubber, half of GraspIt's 2.0"),
    )
}


def material_names() -> list[str]:
    """The known material names, sorted."""
    return sorted(MATERIALS)


def get_material(name: str | Material) -> Material:
    """The material called ``name`` (case and surrounding spaces ignored).

    A :class:`Material` is returned as it is.

    Raises:
        MaterialError: ``name`` is not in :data:`MATERIALS`; the message lists the known ones.
    """
    if isinstance(name, Material):
        return name
    key = str(name).strip().lower()
    try:
        return MATERIALS[key]
    except KeyError:
        raise MaterialError(
            f"unknown material '{name}'; known: {', '.join(material_names())}"
        ) from None

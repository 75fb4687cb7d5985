"""3D nonlinear magnetostatic finite elements (the paper's complete model) on numpy/scipy,
with the per-cell loops compiled by numba.

Modules, one job each: geometry (boxes, materials, coils, bodies), mesh (structured graded
hexahedra), element (lowest-order edge element), gauge (tree-cotree), assembly, cell_kernels
(compiled cell and face loops; the numpy forms in element, assembly and post are their
reference), solver (direct factorisations, Newton), problem (the nonlinear problem on one
mesh), post (forces), pad (the rig's pad), export (VTK, PNG), tables (L(y), flux and force
maps), models (EM models), cli. The public names below are imported on first use, so
``magbrake fem`` and ``magbrake --help`` do not load the solver.
"""
from typing import TYPE_CHECKING

from .._lazy import lazy_package

__all__ = ["Body", "Box", "Coil", "Geometry", "Material", "SymmetryPlane", "HexMesh",
           "MeshControls", "build_mesh", "PadGeometry", "air_gap_m", "pad_geometry", "BodyForce",
           "body_forces", "maxwell_force", "virtual_work_force", "MagnetostaticProblem",
           "Solution"]

lazy_package(__name__, {
    **dict.fromkeys(["Body", "Box", "Coil", "Geometry", "Material", "SymmetryPlane"], "geometry"),
    **dict.fromkeys(["HexMesh", "MeshControls", "build_mesh"], "mesh"),
    **dict.fromkeys(["PadGeometry", "air_gap_m", "pad_geometry"], "pad"),
    **dict.fromkeys(["BodyForce", "body_forces", "maxwell_force", "virtual_work_force"], "post"),
    **dict.fromkeys(["MagnetostaticProblem", "Solution"], "problem"),
})

if TYPE_CHECKING:
    from .geometry import Body, Box, Coil, Geometry, Material, SymmetryPlane
    from .mesh import HexMesh, MeshControls, build_mesh
    from .pad import PadGeometry, air_gap_m, pad_geometry
    from .post import BodyForce, body_forces, maxwell_force, virtual_work_force
    from .problem import MagnetostaticProblem, Solution

"""3D nonlinear magnetostatic finite elements (the paper's complete model) on numpy/scipy,
with the per-cell loops compiled by numba.

Modules, one job each: geometry (boxes, materials, coils, bodies), mesh (structured graded
hexahedra), element (lowest-order edge element), gauge (tree-cotree), assembly, cell_kernels
(compiled cell and face loops; the numpy forms in element, assembly and post are their
reference), solver (direct factorisations, Newton), problem (the nonlinear problem on one
mesh), post (forces), pad (the rig's pad), export (VTK, PNG), tables (L(y), flux and force
maps), models (EM models), cli.
"""
from .geometry import Body, Box, Coil, Geometry, Material, SymmetryPlane
from .mesh import HexMesh, MeshControls, build_mesh
from .pad import PadGeometry, air_gap_m, pad_geometry
from .post import BodyForce, body_forces, maxwell_force, virtual_work_force
from .problem import MagnetostaticProblem, Solution

__all__ = ["Body", "Box", "Coil", "Geometry", "Material", "SymmetryPlane", "HexMesh",
           "MeshControls", "build_mesh", "PadGeometry", "air_gap_m", "pad_geometry", "BodyForce",
           "body_forces", "maxwell_force", "virtual_work_force", "MagnetostaticProblem",
           "Solution"]

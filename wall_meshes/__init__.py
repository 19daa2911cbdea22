"""STL wall geometry for LIGGGHTS ``fix mesh/surface``: the open channel's meshes and their checks."""

from .channel import channel_meshes, rectangle
from .mesh import Mesh, MeshError, read_stl, write_stl
from .validate import validate_mesh, validate_stl

__all__ = ["Mesh", "MeshError", "channel_meshes", "rectangle", "read_stl", "write_stl",
           "validate_mesh", "validate_stl"]

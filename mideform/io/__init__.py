"""Triangle meshes in and out: load with checks and repair, report defects, write results.

``V`` is an (n,3) float64 array of positions, ``F`` an (m,3) int64 array of vertex indices. Bad
user input raises ``MeshError`` with one line that says what is wrong and what to do; input files
are only ever read, outputs are written atomically. One module per concept: ``mesh`` (loading),
``obj_off`` and ``ply`` (the readers), ``gltf`` (glTF and GLB, read by ``gltf_read`` and written
back into the input's own file by ``gltf_write``, both on what ``gltf_format`` defines), ``report`` (defects), ``writers``, ``obj_template`` (an OBJ written like its
input), ``remeshed_writers`` (a remeshed result, new triangles, in its input's format; its glTF
document by ``remeshed_gltf``) and ``errors``.
"""
from .errors import MeshError
from .mesh import LoadedMesh, load_mesh, mesh_from_arrays
from .report import face_components, mesh_report
from .writers import correspondence_colors, write_obj, write_ply

__all__ = [
    "MeshError",
    "LoadedMesh",
    "load_mesh",
    "mesh_from_arrays",
    "mesh_report",
    "face_components",
    "write_obj",
    "write_ply",
    "correspondence_colors",
]

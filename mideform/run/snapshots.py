"""A run's snapshots: ``snapshots/iter_N.obj`` every ``snapshot_every`` iterations, kept in memory
for the figures and read back by a resumed run (with their rest's triangles under --remesh)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

from ..io import load_mesh
from .segments import is_new_topology, write_rest_mesh
from .outputs import write_result_mesh

__all__ = ["in_input_frame", "write_snapshot", "read_snapshots"]


def in_input_frame(run, V: np.ndarray) -> np.ndarray:
    """(n,3) unit-frame vertices -> (n_file_verts,3) in the input's frame and vertex order."""
    return run.loaded.to_file_order(run.transform.invert(V))


def _snapshot_path(out: Path, done: int) -> Path:
    return out / "snapshots" / f"iter_{done:05d}.obj"


def write_snapshot(run, V) -> None:
    """snapshots/iter_N.obj in the input's frame; the unit-frame vertices stay in memory (with their
    rest's triangles under --remesh)."""
    rest = None if run.remeshing is None else run.remeshing.rest
    run.snapshots.append((run.done, V) if rest is None else (run.done, V, rest))
    if is_new_topology(rest):
        write_rest_mesh(_snapshot_path(run.out, run.done), run.loaded, run.transform, rest, V)
    else:
        write_result_mesh(_snapshot_path(run.out, run.done), run.loaded, in_input_frame(run, V))


def read_snapshots(run, rests: dict) -> list:
    """The snapshots a resumed run wrote before, back in the unit frame (the only time they are read);
    rests : {iterations done: the remeshed rest of that snapshot}, from the checkpoint."""
    found = []
    for path in sorted((run.out / "snapshots").glob("iter_*.obj")):
        done = int(path.stem.split("_")[1])
        if done > run.done:
            continue
        mesh = load_mesh(path)
        if run.remeshing is None:
            found.append((done, run.transform.apply(mesh.V_file[run.loaded.vertex_map])))
            continue
        first = next((seg["iteration"] for seg in run.remeshing.segments if seg["remeshed"]), None)
        if done in rests:  # a remeshed rest's triangles, kept with the checkpoint
            found.append((done, run.transform.apply(mesh.V), rests[done]))
        elif first is None or done <= first:  # before the first remesh: the source's
            found.append((done, run.transform.apply(mesh.V_file[run.loaded.vertex_map]), run.remeshing.source_rest))
    return found

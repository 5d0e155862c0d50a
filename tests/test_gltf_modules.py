"""mideform.io's modules: no import cycle among them and no private name taken from another one, so
that the glTF reader and writer stay apart (both import only ``gltf_format``; ``gltf`` re-exports them)."""
from __future__ import annotations

import ast
from pathlib import Path

IO = Path(__file__).resolve().parents[1] / "mideform" / "io"
PACKAGE = "mideform.io"
# private names that io modules outside the glTF code still take from another (errors' message
# helpers, the OBJ/OFF/PLY readers' entry points): they are to become public there, and this list
# only shrinks (a private import not in it fails the test)
KNOWN_PRIVATE = {
    ("mesh", "errors", "_n"),
    ("mesh", "obj_off", "_read_obj"),
    ("mesh", "obj_off", "_read_off"),
    ("mesh", "ply", "_read_ply"),
    ("obj_off", "errors", "_converts"),
    ("obj_off", "errors", "_n"),
    ("obj_off", "errors", "_short"),
    ("ply", "errors", "_converts"),
    ("ply", "errors", "_n"),
    ("ply", "errors", "_short"),
    ("writers", "obj_off", "_captured_output"),
}


def io_imports(source: str, module: str, modules: set[str]) -> list[tuple[str, str | None]]:
    """(imported io module, name or None) for every import of ``source`` (the text of io module
    ``module``, "__init__" for the package) that names a module of mideform.io. ``from . import x``
    is module x where x is one, else name x of the package (``__init__``)."""
    out = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level == 1:
                target = node.module
            elif node.level == 0 and (node.module or "").startswith(PACKAGE):
                target = node.module[len(PACKAGE) + 1:] or None
            else:
                continue  # another package (``from ..geometry``) or outside mideform
            for alias in node.names:
                if target is None and alias.name in modules:
                    out.append((alias.name, None))
                else:
                    out.append((target.split(".")[0] if target else "__init__", alias.name))
        elif isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name.startswith(PACKAGE + "."):
                    out.append((alias.name[len(PACKAGE) + 1:].split(".")[0], None))
    return [(m, name) for m, name in out if m in modules and m != module]


def graph(sources: dict[str, str]) -> dict[str, set[str]]:
    modules = set(sources)
    return {m: {t for t, _ in io_imports(s, m, modules)} for m, s in sources.items()}


def cycles(edges: dict[str, set[str]]) -> list[list[str]]:
    """Every import cycle, found by a depth-first search (each as the path that closes it)."""
    found, state = [], {}

    def visit(m: str, path: list[str]) -> None:
        state[m] = "open"
        for t in sorted(edges.get(m, ())):
            if state.get(t) == "open":
                found.append(path[path.index(t):] + [t])
            elif t not in state:
                visit(t, path + [t])
        state[m] = "done"

    for m in sorted(edges):
        if m not in state:
            visit(m, [m])
    return found


def private_imports(sources: dict[str, str]) -> set[tuple[str, str, str]]:
    modules = set(sources)
    return {(m, t, name) for m, s in sources.items() for t, name in io_imports(s, m, modules)
            if name and name.startswith("_") and not name.startswith("__")}


def io_sources() -> dict[str, str]:
    return {p.stem: p.read_text() for p in IO.glob("*.py")}


def test_the_io_modules_import_one_another_without_a_cycle():
    assert not cycles(graph(io_sources()))


def test_the_gltf_reader_and_writer_import_only_the_shared_module():
    edges = graph(io_sources())
    assert edges["gltf"] >= {"gltf_format", "gltf_read", "gltf_write"}
    for side in ("gltf_read", "gltf_write", "gltf_format"):
        assert not edges[side] & {"gltf", "gltf_read", "gltf_write"}, (side, edges[side])


def test_no_io_module_imports_a_private_name_from_another():
    found = private_imports(io_sources())
    assert found <= KNOWN_PRIVATE, "\n".join(f"{m} imports {t}.{n}" for m, t, n in sorted(found - KNOWN_PRIVATE))


def test_no_io_module_is_over_400_lines():
    long = {name: s.count("\n") for name, s in io_sources().items() if s.count("\n") > 400}
    assert not long, long


def test_the_public_gltf_names_are_there():
    import mideform.io.gltf as gltf
    from mideform.io.gltf_format import GltfSource

    assert set(gltf.__all__) == {"GLTF_EXTENSIONS", "GltfSource", "read_gltf", "write_gltf_like", "gltf_written"}
    assert all(hasattr(gltf, name) for name in gltf.__all__)
    assert gltf.GltfSource is GltfSource and gltf.GLTF_EXTENSIONS == (".glb", ".gltf")


def test_the_checks_see_a_cycle_and_a_private_import():
    """The checks themselves, on made-up modules: the old circle (gltf importing its reader at the
    bottom, the reader importing gltf's private names) is caught, in each spelling of an import."""
    old = {"gltf": "from .gltf_read import read_gltf\n",
           "gltf_read": "from .gltf import _Block, GltfSource\nfrom .errors import MeshError\n",
           "errors": "import numpy as np\n"}
    assert cycles(graph(old)) == [["gltf", "gltf_read", "gltf"]]
    assert private_imports(old) == {("gltf_read", "gltf", "_Block")}
    spelled = {"a": "from mideform.io.b import _x\n", "b": "from . import c\n", "c": "import mideform.io.a\n",
               "__init__": "from .a import y\n", "d": "from . import _z\nfrom ..geometry import _w\n"}
    assert cycles(graph(spelled)) == [["a", "b", "c", "a"]]
    assert private_imports(spelled) == {("a", "b", "_x"), ("d", "__init__", "_z")}

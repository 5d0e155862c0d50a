"""The package's layout is the pipeline: no module imports from a stage after its own, and there
are no import cycles between stages."""
import ast
from pathlib import Path

PACKAGE = Path(__file__).parents[1] / "mideform"
# stages in the order data flows; a module may import from its own stage and earlier ones
ORDER = ["options", "io", "geometry", "parameterization", "render", "guidance", "presets", "config", "flags", "optimize",
         "run", "evaluate", "cli"]


def stage_of(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 and parts[0] == "mideform" and parts[1] in ORDER else None


def module_name(path: Path) -> str:
    return ".".join(path.relative_to(PACKAGE.parent).with_suffix("").parts)


def imports(source: str, module: str) -> set[str]:
    """Absolute names of the mideform modules that ``source`` (the text of ``module``) imports."""
    pkg = module.removesuffix(".__init__") if module.endswith(".__init__") else module.rsplit(".", 1)[0]
    found = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")[: len(pkg.split(".")) - node.level + 1]
                name = ".".join(base + ([node.module] if node.module else []))
            else:
                name = node.module or ""
            found.add(name)
            found.update(f"{name}.{a.name}" for a in node.names)
        elif isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
    return {n for n in found if n.startswith("mideform")}


def test_every_stage_imports_only_itself_and_earlier_stages():
    wrong = []
    for path in PACKAGE.rglob("*.py"):
        own = stage_of(module_name(path))
        if own is None:
            continue
        for name in imports(path.read_text(), module_name(path)):
            other = stage_of(name)
            if other is not None and ORDER.index(other) > ORDER.index(own):
                wrong.append(f"{path.relative_to(PACKAGE)} ({own}) imports {name} ({other})")
    assert not wrong, "\n".join(sorted(wrong))


def test_every_module_is_in_a_stage():
    loose = [p.name for p in PACKAGE.glob("*.py") if p.stem not in ORDER and p.stem != "__init__"]
    dirs = [p.name for p in PACKAGE.iterdir() if p.is_dir() and (p / "__init__.py").is_file()
            and p.name not in ORDER and p.name != "weights"]
    assert not loose and not dirs, (loose, dirs)


def test_the_check_sees_a_backwards_import():
    """The layering check itself: a geometry module importing the renderer is caught."""
    found = imports("from ..render.renderer import Renderer\nfrom . import poisson\n", "mideform.geometry.probe")
    assert {"mideform.render.renderer", "mideform.geometry.poisson"} <= found
    assert ORDER.index(stage_of("mideform.render.renderer")) > ORDER.index("geometry")


def private_imports(source: str) -> list[str]:
    """``from mideform… import _name`` (a private name; dunders such as __version__ are public)."""
    return [f"{node.module}.{a.name}" for node in ast.walk(ast.parse(source))
            if isinstance(node, ast.ImportFrom) and not node.level and (node.module or "").startswith("mideform")
            for a in node.names if a.name.startswith("_") and not a.name.startswith("__")]


def test_no_test_benchmark_script_or_training_module_imports_a_private_name():
    root = PACKAGE.parent
    found = [f"{path.relative_to(root)}: {name}" for folder in ("tests", "benchmarks", "scripts", "training", "notebooks")
             for path in (root / folder).rglob("*.py") for name in private_imports(path.read_text())]
    assert not found, "\n".join(found)
    assert private_imports("from mideform.guidance.clip.encoders.clip import _check_arch, load\n"
                           "from mideform import __version__\n") == ["mideform.guidance.clip.encoders.clip._check_arch"]


def module_imports(source: str, module: str) -> set[str]:
    """The mideform modules ``source`` imports when it is imported (module level, TYPE_CHECKING blocks
    left out; imports inside functions run later and cannot make a circle at import time)."""
    tree = ast.parse(source)
    top = []
    for node in tree.body:
        if isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test):
            continue
        top.append(node)
    text = "\n".join(ast.unparse(n) for n in top if isinstance(n, (ast.Import, ast.ImportFrom, ast.If, ast.Try)))
    return imports(text, module)


def import_graph() -> dict[str, set[str]]:
    modules = {module_name(p): p for p in PACKAGE.rglob("*.py")}
    names = set(modules) | {m.removesuffix(".__init__") for m in modules}
    graph = {}
    for module, path in modules.items():
        own = module.removesuffix(".__init__")
        graph[own] = {n for n in module_imports(path.read_text(), module) if n in names and n != own}
    return graph


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The strongly connected groups of more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in graph.get(v, ()):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            group = []
            while True:
                w = stack.pop()
                on.discard(w)
                group.append(w)
                if w == v:
                    break
            if len(group) > 1:
                out.append(sorted(group))

    for v in list(graph):
        if v not in index:
            visit(v)
    return out


def test_the_package_has_no_import_circle():
    assert cycles(import_graph()) == []
    assert cycles({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == [["a", "b", "c"]]  # the check itself

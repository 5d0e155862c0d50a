"""A wheel (what a non-editable ``pip install .`` installs) carries every subpackage, the scenes, the
bundled weights and the licence; the dependencies are ranges, and the exact versions ``scripts/run``
installs lie inside them."""
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
PYPROJECT = tomllib.loads((ROOT / "pyproject.toml").read_text())


def subpackages() -> list[Path]:
    """Every folder of mideform/ with an ``__init__.py`` (mideform/ itself too), found by walking the tree."""
    return sorted(init.parent for init in (ROOT / "mideform").rglob("__init__.py"))


def source_dir(package: str) -> Path:
    """The folder that holds ``package``, through pyproject's package-dir (its longest matching entry)."""
    mapping = PYPROJECT["tool"]["setuptools"].get("package-dir", {})
    for key in sorted(mapping, key=len, reverse=True):
        if package == key or package.startswith(key + "."):
            return ROOT / mapping[key] / Path(*package[len(key):].split(".")[1:])
    return ROOT / Path(*package.split("."))


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """The wheel of the working tree, built once for this module's tests."""
    pytest.importorskip("setuptools", reason="building a wheel without build isolation needs setuptools")
    out = tmp_path_factory.mktemp("wheel")
    proc = subprocess.run([sys.executable, "-m", "pip", "wheel", str(ROOT), "--no-deps", "--no-build-isolation",
                           "-q", "-w", str(out)], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    (path,) = out.glob("mideform-*.whl")
    return path


def test_the_packages_are_found_not_listed():
    """No hand-written package list (a new subpackage would be left out of it): setuptools finds
    mideform/ and every folder below it from package-dir, which also maps scenes/ to mideform.scenes."""
    setuptools = PYPROJECT["tool"]["setuptools"]
    assert "packages" not in setuptools, "list no packages by hand: the wheel would miss any new subpackage"
    assert setuptools["package-dir"] == {"mideform": "mideform", "mideform.scenes": "scenes"}
    assert source_dir("mideform.weights") == ROOT / "mideform" / "weights"
    assert source_dir("mideform.scenes") == ROOT / "scenes" and (ROOT / "scenes" / "default.xml").is_file()
    found = {p.relative_to(ROOT).as_posix() for p in subpackages()}
    assert {"mideform", "mideform/io", "mideform/guidance/clip/encoders", "mideform/weights"} <= found


@pytest.mark.slow
def test_wheel_has_every_subpackage(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = [f"{p.relative_to(ROOT).as_posix()}/{m.name}" for p in subpackages() for m in sorted(p.glob("*.py"))
               if f"{p.relative_to(ROOT).as_posix()}/{m.name}" not in names]
    assert not missing, "not in the wheel:\n" + "\n".join(missing)
    # nothing but the package and its metadata (no tests/, training/, benchmarks/ as top-level packages)
    assert all(n.startswith(("mideform/", "mideform-")) for n in names), sorted(names)[:20]


@pytest.mark.slow
def test_wheel_has_the_scenes_package_data_and_licence(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    scenes = {f"mideform/scenes/{p.name}" for p in (ROOT / "scenes").glob("*.xml")}
    assert "mideform/scenes/default.xml" in scenes and scenes <= names, f"not in the wheel: {sorted(scenes - names)}"
    assert {"mideform/weights/bundled.safetensors", "mideform/weights/bundled.json"} <= names
    for package, patterns in PYPROJECT["tool"]["setuptools"]["package-data"].items():
        folder = source_dir(package)
        files = {f"{package.replace('.', '/')}/{f.relative_to(folder).as_posix()}"
                 for pattern in patterns for f in folder.glob(pattern) if f.is_file()}
        assert files, f"package-data of {package} ({patterns}) matches no file in {folder}"
        assert files <= names, f"{package}: not in the wheel: {sorted(files - names)}"
    assert any(n.endswith((".dist-info/licenses/LICENSE", ".dist-info/LICENSE")) for n in names), \
        "LICENSE is not in the wheel's metadata"


@pytest.mark.slow
def test_the_installed_package_finds_its_scenes(wheel, tmp_path):
    unpacked = tmp_path / "site"
    zipfile.ZipFile(wheel).extractall(unpacked)
    code = "import mideform.render.renderer as r; print(r.DEFAULT_SCENE)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=tmp_path,
                         env={"PYTHONPATH": str(unpacked), "PATH": "/usr/bin:/bin"}, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert Path(out.stdout.strip()) == unpacked / "mideform" / "scenes" / "default.xml"


def test_dependencies_are_ranges_that_hold_the_pinned_versions():
    """Every core dependency has a lower bound and no exact pin (so mideform installs beside a GPU
    machine's own torch), and every pin of ``scripts/constraints.txt`` lies inside its range."""
    from packaging.requirements import Requirement
    from packaging.utils import canonicalize_name

    deps = [Requirement(r) for r in tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]]
    pins = dict(line.split("==") for line in (ROOT / "scripts" / "constraints.txt").read_text().split()
                if "==" in line and not line.startswith("#"))
    pins = {canonicalize_name(k): v for k, v in pins.items()}
    for req in deps:
        ops = {spec.operator for spec in req.specifier}
        assert ">=" in ops and "==" not in ops, f"{req}: a range with a lower bound, not a pin"
        name = canonicalize_name(req.name)
        assert name in pins, f"{req.name} has no exact version in scripts/constraints.txt"
        assert req.specifier.contains(pins[name]), f"{req.name}=={pins[name]} lies outside {req.specifier}"

"""The notebooks run top to bottom (executed, not just parsed) at tiny settings."""
from pathlib import Path

import nbformat
import pytest
from nbclient import NotebookClient

NOTEBOOKS = sorted((Path(__file__).parents[1] / "notebooks").glob("*.ipynb"))


def test_the_committed_notebooks_are_what_make_notebooks_writes():
    """Each notebook's cells are the ones ``make_notebooks.py`` declares, in order (edit the script,
    not the notebook), and every notebook honours the tiny switch the slow test sets."""
    import importlib.util

    spec = importlib.util.spec_from_file_location("make_notebooks", NOTEBOOKS[0].parent / "make_notebooks.py")
    make = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(make)
    declared = {"quickstart": make.QUICKSTART, "clip_weights_prompts_alpha": make.CLIP, "ablations": make.ABLATIONS}
    assert {p.stem for p in NOTEBOOKS} == set(declared)
    for path in NOTEBOOKS:
        nb = nbformat.read(path, as_version=4)
        cells = [("md" if c.cell_type == "markdown" else "code", c.source) for c in nb.cells]
        assert cells == declared[path.stem], f"{path.name} differs from make_notebooks.py: run it and commit"
        assert any("MIDEFORM_NOTEBOOK_TINY" in src for kind, src in cells if kind == "code")


@pytest.mark.slow
@pytest.mark.parametrize("path", NOTEBOOKS, ids=lambda p: p.stem)
def test_notebook_executes(path, tmp_path, monkeypatch):
    monkeypatch.setenv("MIDEFORM_NOTEBOOK_TINY", "1")
    monkeypatch.setenv("MIDEFORM_NOTEBOOK_OUT", str(tmp_path / "out"))
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")
    nb = nbformat.read(path, as_version=4)
    NotebookClient(nb, timeout=600, kernel_name="python3", resources={"metadata": {"path": str(tmp_path)}}).execute()
    errors = [o for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []) if o.get("output_type") == "error"]
    assert not errors
    text = "".join(o.get("text", "") for c in nb.cells if c.cell_type == "code" for o in c.get("outputs", []))
    assert "tiny settings" in text

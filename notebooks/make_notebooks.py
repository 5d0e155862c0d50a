"""Writes the notebooks in this folder from the cells below (run after editing, commit the result).

    python notebooks/make_notebooks.py

Each notebook reads MIDEFORM_NOTEBOOK_TINY=1 (set by the test suite) to run at tiny settings.
"""
from pathlib import Path

import nbformat as nbf

HERE = Path(__file__).parent

SETUP = '''import os, json
from pathlib import Path
TINY = os.environ.get("MIDEFORM_NOTEBOOK_TINY") == "1"  # the test suite runs notebooks at tiny settings
OUT = Path(os.environ.get("MIDEFORM_NOTEBOOK_OUT", "out/notebooks"))
PRESET = "tiny" if TINY else "demo"
# tiny settings still use the shipped bundled model; auto: CLIP ViT-B/32 if its weights are here, else bundled
ENCODER = "bundled" if TINY else "auto"
print("tiny settings" if TINY else "full settings", "->", OUT)'''

QUICKSTART = [
    ("md", "# mideform quickstart\n\nLoad a mesh, preview it, deform it towards a text prompt, look at the "
           "renders and the loss curve, and write the result."),
    ("code", SETUP),
    ("md", "## A mesh\nAny OBJ/PLY/OFF works (`mideform.geometry.load_mesh`); here a procedural sphere, written to disk."),
    ("code", '''from mideform.geometry.shapes import icosphere
from mideform.io import write_obj, load_mesh
from mideform.geometry.inspection import inspect_mesh
from mideform.render.previews import render_previews
V, F = icosphere(2 if TINY else 3)
(OUT / "quickstart").mkdir(parents=True, exist_ok=True)
write_obj(OUT / "quickstart" / "sphere.obj", V, F)
report = inspect_mesh(OUT / "quickstart" / "sphere.obj")
print(json.dumps({k: report[k] for k in ("vertices", "faces", "components", "poisson_stretch_error")}))'''),
    ("md", "## Preview\nFront, side, back and top: check the orientation before a long run."),
    ("code", '''from IPython.display import Image, display
paths = render_previews(OUT / "quickstart" / "sphere.obj", OUT / "quickstart" / "preview", res=48 if TINY else 256, spp=2 if TINY else 16)
display(Image(filename=str(paths[-1])))'''),
    ("md", "## Deform\n`mideform.run.deform` mirrors `mideform deform`; the result keeps the input's vertex order."),
    ("code", '''from mideform.run import deform
run = OUT / "quickstart" / "cube"
summary = deform(OUT / "quickstart" / "sphere.obj", "a cube", "a sphere", run, preset=PRESET, encoder=ENCODER,
                 resume=True, progress=not TINY)
print(summary["iterations_done"], "iterations in", summary["wall_time_s"], "s; final losses", summary["final_losses"])'''),
    ("code", '''display(Image(filename=str(run / "figures" / "side_by_side.png")))
display(Image(filename=str(run / "renders" / "result_front.png")))'''),
    ("md", "## Loss curve"),
    ("code", '''import matplotlib.pyplot as plt
rows = [json.loads(line) for line in (run / "log.jsonl").read_text().splitlines()]
for key in ("clip", "delta_clip", "identity"):
    plt.plot([r["iter"] for r in rows], [r[key] for r in rows], label=key)
plt.xlabel("iteration"); plt.legend(); plt.show()'''),
    ("md", "## The result\n`result.obj` is in the input's frame; the PLYs carry correspondence colours."),
    ("code", '''result = load_mesh(run / "result.obj")
assert result.n_file_verts == len(V)
print(sorted(p.name for p in run.iterdir()))'''),
]

CLIP = [
    ("md", "# Real CLIP weights, prompts and α\n\nmideform never downloads on its own. Point it at weights you "
           "have, check prompts before a long run, and choose how strongly the identity regulariser α holds "
           "the shape."),
    ("code", SETUP),
    ("md", "## Where weights come from\n`--encoder ViT-B-32` looks in the Hugging Face cache (`HF_HOME`); "
           "`--encoder ViT-B-32:/path/open_clip_model.safetensors` takes a file; `MIDEFORM_ALLOW_DOWNLOAD=1` lets "
           "open_clip fetch it once. Without them you get one line saying what is missing:"),
    ("code", '''from mideform.guidance.clip.encoders import EncoderError, load_encoder
try:
    load_encoder("ViT-B-32:openai")
    print("CLIP ViT-B/32 weights found")
except EncoderError as exc:
    print(exc)'''),
    ("md", "## Prompts\nEach prompt is checked against the text encoder's context length (tokenizers truncate silently)."),
    ("code", '''enc = load_encoder(ENCODER)
for prompt in ["a giraffe", "a 3D render of a tall twisted box", "a " + "very " * 80 + "long prompt"]:
    try:
        enc.check_prompt(prompt)
        print(f"ok   {enc.count_tokens(prompt):3d} tokens: {prompt[:50]}")
    except EncoderError as exc:
        print("FAIL", exc)'''),
    ("md", "## α: how far the shape may move\nLarger α keeps the Jacobians closer to the source's; we measure the mean vertex displacement."),
    ("code", '''import numpy as np
from mideform.run import deform
from mideform.io import load_mesh
from mideform.geometry.shapes import icosphere
V, F = icosphere(2)
moved = {}
for alpha in (0.05, 0.5, 5.0):
    out = OUT / "alpha" / f"alpha_{alpha}"
    print(f"alpha {alpha}:")
    deform((V, F), "a tall cone", "a sphere", out, preset=PRESET, encoder=enc, alpha=alpha, resume=True,
           progress=not TINY, figures=False)
    moved[alpha] = float(np.linalg.norm(load_mesh(out / "result.obj").V - V, axis=1).mean())
print(moved)'''),
]

ABLATIONS = [
    ("md", "# Ablations: Jacobians vs vertices, with and without view consistency\n\nThe paper's Table 1 on a "
           "small set, through `mideform sweep`: self-intersections, distortion and CLIP R-precision per variant."),
    ("code", SETUP),
    ("code", '''import sys
import yaml
import mideform
from mideform.io import write_obj
from mideform.geometry.shapes import icosphere
sys.path.insert(0, str(Path(mideform.__file__).resolve().parents[1]))  # the repository root, for training/
from training.families import attributed_shape
import numpy as np
folder = OUT / "ablations"
folder.mkdir(parents=True, exist_ok=True)
write_obj(folder / "sphere.obj", *icosphere(2 if TINY else 3))
write_obj(folder / "capsule.obj", *attributed_shape("capsule", rng=np.random.default_rng(0), subdivisions=2 if TINY else 3))
# 6 runs of 60 iterations each at full settings: 100 took 10.2 minutes on 2 cores
opts = {"preset": PRESET, "encoder": ENCODER} if TINY else {"preset": PRESET, "encoder": ENCODER, "iters": 60}
rows = []
for mesh, prompt in (("sphere.obj", "a cube"), ("capsule.obj", "a tall cone")):
    for variant in ({}, {"param": "vertices"}, {"vc": False}):
        rows.append({"mesh": mesh, "prompt": prompt, "base_prompt": "a sphere", "options": dict(opts, **variant)})
(folder / "manifest.yaml").write_text(yaml.safe_dump(rows))
print(len(rows), "rows")'''),
    ("code", '''from mideform.evaluate.sweep import sweep
result = sweep(folder / "manifest.yaml", folder / "sweep", eval_encoder=ENCODER, log=print)  # a line per row
print((folder / "sweep" / "variants.md").read_text())'''),
    ("code", '''from IPython.display import Image, display
display(Image(filename=str(folder / "sweep" / "plots" / "variants.png")))'''),
]


def build(cells, name):
    nb = nbf.v4.new_notebook()
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    nb.cells = [nbf.v4.new_markdown_cell(src) if kind == "md" else nbf.v4.new_code_cell(src) for kind, src in cells]
    nbf.write(nb, HERE / name)


if __name__ == "__main__":
    build(QUICKSTART, "quickstart.ipynb")
    build(CLIP, "clip_weights_prompts_alpha.ipynb")
    build(ABLATIONS, "ablations.ipynb")

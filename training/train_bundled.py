"""Train mideform's bundled text–image ViT on renders of procedural shapes.

    python training/train_bundled.py [--steps 4000] [--shapes 6000] [--out mideform/weights] [--help]

The shipped weights come from six stages, each from the weights of the one before (``--init``):
``mideform/weights/bundled.md`` lists their commands and ``training/reproduce.py`` replays them.

Data (``datasets``): shapes from ``training.families.attributed_shape`` (7 families × size ×
deformation/surface attributes) and ``training.objects`` (8 procedural object families and spot),
rendered by mideform's own renderer with the random cameras, lights and backgrounds that
deformation uses, captioned from their parameters ("a tall twisted box", ``captions``); some size
+ modifier combinations are held out entirely. With ``--pairs``, shapes rendered plain and with an
attribute from the same views, and with ``--family-changes`` the sphere and the sphere turned into
another family, for the direction loss (``directions``). Model: an open_clip CLIP (ViT image tower
with a convolutional stem, small text transformer) built from ``settings.MODEL_CONFIG``, so it runs
through the same ``ClipEncoder`` code as CLIP. Loss: ``objective``. Scores: ``evaluation``.

Seeded and reproducible; writes ``bundled.safetensors`` (float16), ``bundled.json`` (config,
data, settings, training curve, held-out scores), ``bundled.md`` and ``training_curve.png`` to
``--out`` (``report``); ``--report-only`` scores the weights already there again.
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import torch
from safetensors.torch import save_file
from tqdm import tqdm

# the repository root, so that training's modules import when this file is run as a script
sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from mideform.guidance.clip.encoders.clip import ClipEncoder  # noqa: E402
from training.batch import draw_batch, encode_parts  # noqa: E402
from training.captions import GENERIC, OBJECT_FAMILIES, split_combos, with_generic  # noqa: E402
from training.datasets import change_set, pair_set, shape_set  # noqa: E402
from training.evaluation import eval_captions, eval_sets, retrieval  # noqa: E402
from training.families import DEFORMS, FAMILIES, SIZES, SURFACES  # noqa: E402
from training.objective import Objective, generic_rows, pair_targets  # noqa: E402
from training.report import init_record, report  # noqa: E402
from training.settings import MODEL_CONFIG, TrainConfig, parse_config  # noqa: E402


def load_data(cfg: TrainConfig, train_c, captions, generic_of):
    """(shapes, pairs, eval sets, names of the sets read from ``--cache``) of the training combos
    ``train_c`` and the trained ``captions`` (``generic_of``: each combo's generic caption's row):
    ``shapes`` {"imgs", "labels"}; ``pairs`` None, or {"plain", "attributed"}, the attribute pairs
    followed by the family changes, with their ``targets`` (``objective.PairTargets``)."""
    data, cached = shape_set(cfg, train_c, lambda: eval_sets(cfg.settings()))
    reused = ["shapes"] if cached else []  # the render sets read from --cache (bundled.md says so)
    evals = {name: (data[f"ev_{name}"], data[f"lab_{name}"], caps)
             for name, caps in eval_captions(cfg.settings()).items()}
    pairs = None
    if cfg.pairs:
        pairs, cached = pair_set(cfg, train_c)
        reused += ["pairs"] if cached else []
        changes = None
        if cfg.family_changes:  # sphere → cube etc., whose text changes ("a sphere" → "a cube") follow the attributes'
            changes, cached = change_set(cfg)
            reused += ["family changes"] if cached else []
        generic = None
        if cfg.pair_generic:  # each pair's generic text change too, "an object" → "a tall object"
            generic = (generic_rows(captions, generic_of)[1], generic_of)
        targets = pair_targets(train_c, pairs["labels"], None if changes is None else changes["labels"], generic)
        pairs = {k: pairs[k] if changes is None else np.concatenate([pairs[k], changes[k]])
                 for k in ("plain", "attributed")} | {"targets": targets}
    return data, pairs, evals, reused


def train(cfg: TrainConfig) -> dict:
    """Train one stage as ``cfg`` says, write its weights, bundled.json and report; return the report's scores."""
    torch.manual_seed(cfg.seed)
    torch.set_num_threads(cfg.threads)
    t0 = time.time()
    train_c, held_c = split_combos(cfg.held_out, cfg.seed, cfg.rounded_captions, cfg.held_out_objects,
                                   bool(cfg.objects))
    captions, generic_of, generic_c = with_generic(train_c) if cfg.generic else ([c[3] for c in train_c], None, [])
    shapes, pairs, evals, reused = load_data(cfg, train_c, captions, generic_of)
    imgs, labels = shapes["imgs"], shapes["labels"]
    t_data = time.time() - t0

    init = init_record(cfg.init) if cfg.init else None  # read before --out's files are replaced
    enc = ClipEncoder("bundled", cfg.init, config=MODEL_CONFIG, seed=cfg.seed)
    model = enc.model
    model.requires_grad_(True)
    model.train()  # BatchNorm of the stem uses batch statistics while training
    tokens = enc.tokenizer(captions)
    objective = Objective(cfg, train_c, captions, generic_of, generic_c, pairs and pairs["targets"],
                          MODEL_CONFIG["embed_dim"])
    params = list(model.parameters()) + objective.parameters()
    opt = torch.optim.AdamW(params, lr=cfg.lr, weight_decay=0.05)
    warm = max(1, min(cfg.warmup, cfg.steps // 2))
    sched = torch.optim.lr_scheduler.LambdaLR(
        opt, lambda t: min(1.0, (t + 1) / warm) * 0.5 * (1 + np.cos(np.pi * min(1.0, t / cfg.steps))))
    rng = np.random.default_rng(cfg.seed)
    pair_families = pairs["targets"].family if pairs and cfg.direction_both else None
    curve = []
    bar = tqdm(range(cfg.steps), desc="train", unit="step")
    t1 = time.time()
    for step in bar:
        batch = draw_batch(rng, imgs, labels, cfg.batch, pairs, cfg.pair_batch, pair_families)
        emb = encode_parts(model, enc.preprocess, batch.parts)
        loss, logits, terms = objective(model, emb, model.encode_text(tokens), batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 5.0)
        opt.step()
        sched.step()
        acc = float((logits.argmax(1) == batch.y).float().mean())
        if step % 10 == 0 or step == cfg.steps - 1:
            curve.append({"step": step, "loss": round(float(loss.detach()), 4), "train_acc": round(acc, 3),
                          "lr": sched.get_last_lr()[0], "time_s": round(time.time() - t1, 1)}
                         | {name: round(float(term.detach()), 4) for name, term in terms.items()})
            bar.set_postfix(loss=f"{float(loss.detach()):.3f}", acc=f"{acc:.2f}")
        if cfg.eval_every and (step + 1) % cfg.eval_every == 0:
            model.eval()
            scores = retrieval(enc, *evals["held_out_captions"])
            tqdm.write(f"step {step + 1}: held-out {json.dumps(scores)}")
            curve[-1]["held_out_image_to_text_R@1"] = scores["image_to_text_R@1"]
            curve[-1]["held_out_text_to_image_R@1"] = scores["text_to_image_R@1"]
            model.train()
    t_train = time.time() - t1
    model.eval()
    model.requires_grad_(False)
    scores = {name: retrieval(enc, *sets) for name, sets in evals.items()}
    print(json.dumps(scores, indent=2))

    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().to(torch.float16).contiguous() for k, v in model.state_dict().items()}
    save_file(state, str(out / "bundled.safetensors"))
    meta = {
        "model_config": MODEL_CONFIG,
        "data": {"families": FAMILIES, "objects": OBJECT_FAMILIES if cfg.objects else (),
                 "sizes": SIZES, "deforms": DEFORMS, "surfaces": SURFACES,
                 "generic": GENERIC if cfg.generic else None,
                 "train_captions": captions, "held_out_captions": [c[3] for c in held_c],
                 "train_images": int(len(imgs)), "shapes": cfg.shapes, "object_shapes": cfg.objects,
                 "views_per_shape": cfg.views, "render_res": cfg.res, "spp": cfg.spp,
                 "eval_images": {name: int(len(sets[0])) for name, sets in evals.items()}},
        "settings": cfg.settings(),
        "curve": curve,
        "scores": scores,
        "time_s": {"data": round(t_data, 1), "train": round(t_train, 1)}
        | ({"renders_reused": reused} if reused else {}),
        "torch": torch.__version__,
    }
    if init is not None:
        meta["init"] = init
    (out / "bundled.json").write_text(json.dumps(meta, indent=1) + "\n")
    print(f"wrote {out / 'bundled.safetensors'} ({(out / 'bundled.safetensors').stat().st_size / 1e6:.1f} MB) "
          f"and {out / 'bundled.json'}; data {t_data:.0f} s, training {t_train:.0f} s")
    return report(out, evals, cfg.reference_meshes)


def main(argv=None):
    cfg = parse_config(argv, __doc__.splitlines()[0])
    if cfg.report_only:
        return report(Path(cfg.out), reference_meshes=cfg.reference_meshes)
    return train(cfg)


if __name__ == "__main__":
    main()

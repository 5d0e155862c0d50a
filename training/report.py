"""A run's report: the shipped (float16) weights scored again, ``bundled.md`` and ``training_curve.png``.

``report`` scores the weights in a run's folder and writes both beside its ``bundled.json``;
``markdown`` is the text of ``bundled.md`` from a ``bundled.json`` alone, so that the shipped
``mideform/weights/bundled.md`` can be checked against its record (``tests/test_training.py``).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from mideform.guidance.clip.encoders.clip import ClipEncoder
from training.evaluation import direction_eval, direction_scores, eval_sets as render_eval_sets, retrieval
from training.families import MILD, MILD_SURFACE, ROUNDNESS
from training.settings import command

__all__ = ["report", "markdown", "init_record", "times", "plot_curve"]


def init_record(path: str) -> dict:
    """What a run started from (``--init``): the weights' hash and their own run's settings, scores
    and times (from the bundled.json beside them), so that the chain of runs can be repeated."""
    path = Path(path)
    rec = {"weights": str(path), "sha256": hashlib.sha256(path.read_bytes()).hexdigest()}
    meta_path = path.with_suffix(".json")
    if meta_path.is_file():
        prev = json.loads(meta_path.read_text())
        rec.update({k: prev[k] for k in ("settings", "scores_shipped", "time_s", "init") if k in prev})
        if "settings" in rec:
            rec["settings"].setdefault("rounded", 0.0)  # trained before edges could be rounded
    return rec


def report(out: Path, eval_sets: dict | None = None, reference_meshes: str | None = None) -> dict:
    """Score the *shipped* (float16) weights in ``out`` and write ``bundled.md`` and ``training_curve.png``.

    eval_sets : {name: (images, labels, captions)}; rendered again from bundled.json's settings when None.
    reference_meshes : folder of the reference meshes (``training/reference_meshes.py``), scored when it
        exists (they are never trained on).
    Adds "scores_shipped" (and with pairs "direction_scores_shipped") to bundled.json; returns the first.
    """
    from training.reference_meshes import reference_sets

    out = Path(out)
    meta = json.loads((out / "bundled.json").read_text())
    settings = meta["settings"]
    eval_sets = eval_sets or render_eval_sets(settings)
    enc = ClipEncoder("bundled", str(out / "bundled.safetensors"), config=meta["model_config"])
    if reference_meshes:
        eval_sets = {**eval_sets, **reference_sets(reference_meshes, settings["res"], settings["spp"], settings["seed"])}
    shipped = {name: retrieval(enc, *sets) for name, sets in eval_sets.items()}
    meta["scores_shipped"] = shipped
    if settings.get("pairs"):
        meta["direction_scores_shipped"] = direction_scores(enc, *direction_eval(settings))
    (out / "bundled.json").write_text(json.dumps(meta, indent=1) + "\n")
    plot_curve(meta["curve"], out / "training_curve.png")
    (out / "bundled.md").write_text(markdown(meta))
    print(json.dumps(shipped, indent=2))
    return shipped


def plot_curve(curve: list[dict], path: Path) -> None:
    """The training loss, and the batch's caption accuracy with the held-out R@1 of the evaluations, by step."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(10, 3.6))
    ax[0].plot([c["step"] for c in curve], [c["loss"] for c in curve])
    ax[0].set(xlabel="step", ylabel="training loss", title="loss")
    evals = [c for c in curve if "held_out_image_to_text_R@1" in c]
    ax[1].plot([c["step"] for c in curve], [c["train_acc"] for c in curve], label="train batch caption accuracy", alpha=0.6)
    for key, label in (("held_out_image_to_text_R@1", "held-out image→text R@1"),
                       ("held_out_text_to_image_R@1", "held-out text→image R@1")):
        pts = [c for c in evals if key in c]
        if pts:
            ax[1].plot([c["step"] for c in pts], [c[key] for c in pts], "o-", label=label)
    ax[1].set(xlabel="step", ylim=(0, 1), title="accuracy / recall")
    ax[1].legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)


def times(time_s: dict) -> str:
    """'712 s of rendering, 1018 s of training' for a run's ``time_s``, naming the renders it read from
    ``--cache`` (made, and timed, by an earlier run)."""
    reused = time_s.get("renders_reused")
    names = reused and (reused[0] if len(reused) == 1 else ", ".join(reused[:-1]) + " and " + reused[-1])
    return (f"{time_s['data']:.0f} s of rendering"
            + (f", the {names} read from the `--cache` of an earlier run" if reused else "")
            + f", {time_s['train']:.0f} s of training")


def _edges_note(settings: dict) -> str:
    """The data paragraph's sentence on rounded edges ('' for a run with sharp edges only)."""
    if not settings.get("rounded"):
        return ""
    note = (f"{settings['rounded']:.0%} of the boxes, cylinders, cones and pyramids have rounded edges "
            f"(superellipsoid exponent {ROUNDNESS[0]:g}–{ROUNDNESS[1]:g}, log-uniform).")
    if settings.get("rounded_captions"):
        note += (f" Plain ones (no size or modifier) with an exponent below {settings['rounded_captions']:g} are "
                 "captioned \"a rounded cube\" (cylinder, cone, pyramid); the plain captions keep the sharp and "
                 "nearly sharp ones.")
    if settings.get("plain_shapes"):
        note += f" {settings['plain_shapes']} more shapes are drawn from the captions without size or modifier."
    return note + "\n"


def _mild_note(settings: dict) -> str:
    """The data paragraph's sentence on mild attribute strengths ('' for a run without them)."""
    if not settings.get("mild"):
        return ""
    bands = ", ".join(f"{k} {lo:g}–{hi:g}" for k, (lo, hi) in MILD.items())
    return (f"{settings['mild']:.0%} of the shapes with a size or modifier have it at a mild strength, below "
            f"the usual range ({bands}; bumps, spikes and ridges at {MILD_SURFACE[0]:g}–{MILD_SURFACE[1]:g} of "
            "their height), captioned as the others: a plain caption's score falls off gradually as a shape "
            "departs from the plain shape.\n")


def _directions_note(settings: dict, ds: dict) -> str:
    """The **Directions** paragraph of a run with pairs: what its direction loss asked, and ``ds``,
    the shipped weights' ``direction_scores``."""
    asked = [f"weight {settings['direction_weight']:g}"]
    if settings.get("pair_mild"):
        whose = "" if settings.get("pair_mild_objects") else "primitives' "
        asked.append(f"{settings['pair_mild']:.0%} of the {whose}pairs at a mild strength")
    if settings.get("direction_both"):
        asked.append("both ways, text change to image change too, in batches with two pairs of each family")
    if settings.get("pair_generic"):
        asked.append(f"and, with weight {settings['pair_generic']:g}, its generic text change ('an object' → 'a tall "
                     "object') among the generic ones")
    if settings.get("family_changes"):
        asked.append(f"{settings['family_changes']} more pairs were a sphere and the sphere blended towards a cube, "
                     f"cylinder, cone, pyramid or capsule ({settings['change_mild']:.0%} of them part of the way), "
                     "whose text change is 'a sphere' → 'a cube' etc., the demo's own edit")
    return (f"\n**Directions** (the directional loss's: `training/directions.py`). {settings['pairs']} shapes were "
            f"also rendered plain and with an attribute from the same {settings['views']} views, and each step "
            f"{settings['pair_batch']} such pairs' image change E(attributed) − E(plain) was asked to retrieve its "
            f"caption's text change ({'; '.join(asked)}). On {ds['n_pairs']} new pairs, one per "
            f"training caption with a size or modifier, among {ds['n_directions']} text changes: R@1 "
            f"{ds['change_to_text_change_R@1']:.3f}, R@5 {ds['change_to_text_change_R@5']:.3f}, mean cosine to "
            f"the own change {ds['mean_cosine_to_own_change']:.3f}.\n")


def _objects_note(data: dict, settings: dict) -> str:
    """The data paragraph's sentences on the object families, generic captions and the meshes' licences."""
    note = ""
    if data.get("objects"):
        note = (f"\n{data['object_shapes']} more shapes (with the same views) are objects: "
                f"{', '.join(data['objects'][:-1])} (procedural families with their parts' sizes drawn from ranges, "
                "`training/objects.py`) and spot the cow, with the same sizes and modifiers (surface detail along "
                "the vertex normals); their parameters come from the first 80 % of each range, the last 20 % is "
                "held out.")
    if data.get("generic"):
        note += (f" Every image also answers to its generic caption (\"a tall {data['generic']}\"), with "
                 f"weight {settings['generic']:g} in the image→text target.")
    if note:
        note += ("\n\n**Training meshes and their licences.** The primitives and the object families are "
                 "generated by this repository's code (`training/families.py`, `training/objects.py`; MIT, "
                 "as the package). Spot (`training/data/spot.obj`) is Keenan Crane's, from his 3D model "
                 "repository, released under CC0 1.0 (public domain). No other mesh is trained on; the "
                 "reference meshes of `../shared/meshes` (licences not all known) are used only for the "
                 "held-out rows below.\n")
    return note


def _trained(meta: dict) -> str:
    """The report's first sentence: the run's command, or each stage's when it went on from others (``--init``)."""
    runs = [meta]  # this run, then the ones it went on from (--init), newest first
    while "init" in runs[-1]:
        runs.append(runs[-1]["init"])
    runs = [r for r in reversed(runs) if "settings" in r]
    # each stage's --init was the stage before's output (a path of that day); training/reproduce.py chains them
    stages = [f"`{command({k: v for k, v in r['settings'].items() if k != 'init'})}` ({times(r['time_s'])})"
              for r in runs]
    if len(stages) > 1:
        return ("Trained in stages, each starting from the weights of the one before:\n\n"
                + "\n".join(f"{i + 1}. {st}" for i, st in enumerate(stages)) + "\n\n"
                f"on 2 CPU cores (torch {meta['torch']}): {sum(r['time_s']['train'] for r in runs) / 3600:.1f} h "
                f"of training in all.")
    return f"Trained by `{command(meta['settings'])}` ({times(meta['time_s'])}) on 2 CPU cores (torch {meta['torch']})."


def markdown(meta: dict) -> str:
    """The text of ``bundled.md`` for a run's ``bundled.json`` ``meta`` (with its ``scores_shipped``)."""
    d, settings, mc = meta["data"], meta["settings"], meta["model_config"]
    rows = "\n".join(f"| {name.replace('_', ' ')} | {sc['n_captions']} | {sc['n_images']} | "
                     f"{sc['image_to_text_R@1']:.3f} | {sc['image_to_text_R@5']:.3f} | "
                     f"{sc['text_to_image_R@1']:.3f} | {sc['text_to_image_R@5']:.3f} |"
                     for name, sc in meta["scores_shipped"].items())
    directions = (_directions_note(settings, meta["direction_scores_shipped"])
                  if "direction_scores_shipped" in meta else "")
    return f"""# The bundled encoder

{_trained(meta)} Weights: `bundled.safetensors` (float16); config, data, settings, the whole training curve
(of the last stage) and the scores: `bundled.json`.

**Model.** An open_clip CLIP: ViT image tower ({mc['vision_cfg']}) with a convolutional
stem ({mc.get('conv_stem')}, `mideform/guidance/clip/encoders/stem.py`) in place of the patchify layer;
text transformer {mc['text_cfg']}; embedding {mc['embed_dim']}.

**Data.** {d['shapes']} procedural shapes ({', '.join(d['families'])}; sizes {', '.join(d['sizes'])};
modifiers {', '.join(d['deforms'] + d['surfaces'])}), {d['views_per_shape']} views each
({d['train_images']} images in all, {d['render_res']}² at {d['spp']} spp, `{settings['camera']}` cameras of
`mideform.render.cameras.sample_cameras`, its lights and random backgrounds), captioned from their parameters:
{len(d['train_captions'])} training captions. Held out: {len(d['held_out_captions'])} size + modifier
combinations whose captions are never trained on ({', '.join(d['held_out_captions'])}), rendered
{settings['held_out_instances']} times each from new shape instances.{_objects_note(d, settings)}
{_edges_note(settings)}{_mild_note(settings)}
**Scores of the shipped float16 weights** (R@k: the right caption among the k best of that set's
captions, image→text per image; text→image: an image of that caption among the k best images):

| evaluation set | captions | images | image→text R@1 | R@5 | text→image R@1 | R@5 |
|---|---|---|---|---|---|---|
{rows}
{directions}
Reference rows (never trained on; only where `../shared/meshes` exists, `training/reference_meshes.py`):
"reference category" ranks the plain captions of all families for chair1–2, vase1–3 and donkey
(an animal); "reference attributes" ranks "a tall chair", "a twisted vase", … for the same meshes with
each size or modifier applied; "reference generic" ranks "a tall object", … for meshes of categories
the model never saw (shoes, guitar, fish, bird, hand, alien, bust).

![training curve](training_curve.png)
"""

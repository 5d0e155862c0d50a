"""Sweep manifests: YAML or CSV rows of (mesh, prompt, base prompt, options), checked before anything runs."""
from __future__ import annotations

import csv
import hashlib
import io
import json
from dataclasses import dataclass, field, fields
from pathlib import Path

from ...config import DeformConfig, parse_setting

__all__ = ["Row", "read_manifest", "variant_of", "ManifestError"]


class ManifestError(ValueError):
    """The manifest file itself cannot be read; one line."""


@dataclass
class Row:
    """One manifest row: what to deform into what, with which settings."""

    index: int
    mesh: str
    prompt: str
    base_prompt: str | None = None
    options: dict = field(default_factory=dict)
    problem: str | None = None  # set when the row cannot run (reported in the table)

    @property
    def variant(self) -> str:
        return variant_of(self.options)

    @property
    def id(self) -> str:
        key = json.dumps([self.mesh, self.prompt, self.base_prompt, self.options], sort_keys=True)
        stem = Path(self.mesh).stem or "mesh"
        return f"{stem}-{self.variant}-{hashlib.sha1(key.encode()).hexdigest()[:8]}"


def variant_of(options: dict) -> str:
    """The row's variant from its options, e.g. 'vertices', 'no-vc', 'region-sym-x', 'image' or
    'default': the ablations and the control features, joined by '-'."""
    parts = []
    if options.get("param") == "vertices":
        parts.append("vertices")
    if options.get("vc") is False:
        parts.append("no-vc")
    for key in ("region", "anchors"):
        if options.get(key):
            parts.append(key)
    if options.get("symmetry"):
        parts.append(f"sym-{options['symmetry']}")
    if options.get("image_prompt"):
        parts.append("image")
    if len(options.get("prompt") or ()) > 1 or options.get("prompt_weights"):
        parts.append("weighted")
    return "-".join(parts) or "default"


_FILE_OPTIONS = ("region", "anchors", "image_prompt", "base_image")  # paths relative to the manifest


_SETTINGS = {f.name for f in fields(DeformConfig)}


def _parse_options(text) -> dict:
    if text is None or text == "":
        return {}
    if isinstance(text, dict):
        items = text.items()
    else:  # CSV: "param=vertices;vc=false;iters=50"
        items = []
        for part in str(text).replace(",", ";").split(";"):
            if part.strip():
                if "=" not in part:
                    raise ValueError(f"option {part.strip()!r} is not key=value")
                k, v = part.split("=", 1)
                items.append((k.strip().replace("-", "_"), v))
    out = {}
    for k, v in items:
        k = k.replace("-", "_")
        if k not in _SETTINGS:
            raise ValueError(f"unknown option {k!r}")
        out[k] = parse_setting(k, v)  # by the type DeformConfig declares
    return out


def _relative_to(folder: Path, value):
    """A file option's path(s) resolved against the manifest's folder (box: specs as they are)."""
    if isinstance(value, (tuple, list)):
        return tuple(_relative_to(folder, v) for v in value)
    value = str(value)
    return value if value.startswith("box:") else str((folder / value).resolve())


def read_manifest(path) -> list[Row]:
    """Rows of a YAML (list of mappings) or CSV (columns mesh, prompt, base_prompt, options) manifest.

    Mesh paths are relative to the manifest's folder. Bad rows are kept with ``problem`` set;
    duplicates of an earlier row are marked as such. Raises ManifestError if the file is unusable.
    """
    path = Path(path)
    if not path.is_file():
        raise ManifestError(f"{path}: manifest not found")
    text = path.read_text()
    if path.suffix.lower() in (".yaml", ".yml"):
        import yaml

        try:
            data = yaml.safe_load(text)
        except yaml.YAMLError as exc:
            raise ManifestError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
        if isinstance(data, dict) and "rows" in data:
            data = data["rows"]
        if not isinstance(data, list):
            raise ManifestError(f"{path}: expected a list of rows (mesh, prompt, base_prompt, options)")
        raw = data
    elif path.suffix.lower() == ".csv":
        raw = list(csv.DictReader(io.StringIO(text)))
        if raw and not {"mesh", "prompt"} <= set(raw[0]):
            raise ManifestError(f"{path}: the CSV needs columns mesh, prompt (and base_prompt, options)")
    else:
        raise ManifestError(f"{path}: use a .yaml/.yml or .csv manifest")
    rows, seen = [], {}
    for i, r in enumerate(raw):
        if not isinstance(r, dict):
            rows.append(Row(i, "", "", problem=f"row {i} is not a mapping"))
            continue
        mesh = str(r.get("mesh") or "")
        prompts = r.get("prompt") or ""
        several = isinstance(prompts, list)  # YAML: prompt: [a cube, a cone], weighted by prompt_weights
        row = Row(i, str((path.parent / mesh).resolve()) if mesh else "",
                  " + ".join(map(str, prompts)) if several else str(prompts), (r.get("base_prompt") or None))
        try:
            row.options = _parse_options(r.get("options"))
            if several:
                row.options["prompt"] = tuple(str(p) for p in prompts)
            for key in _FILE_OPTIONS:
                if row.options.get(key):
                    row.options[key] = _relative_to(path.parent, row.options[key])
        except ValueError as exc:
            row.problem = f"bad options: {exc}"
        if not row.problem and not mesh:
            row.problem = "no mesh given"
        elif not row.problem and not Path(row.mesh).is_file():
            row.problem = f"mesh not found: {mesh}"
        elif not row.problem and not row.prompt.strip() and not row.options.get("image_prompt"):
            row.problem = "empty prompt"
        if not row.problem:
            if row.id in seen:
                row.problem = f"duplicate of row {seen[row.id]}"
            else:
                seen[row.id] = i
        rows.append(row)
    return rows

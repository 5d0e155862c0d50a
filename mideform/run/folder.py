"""A run's folder: what says whose it is (``config.json``), whether it may be resumed, and its log.

A folder is a run's when it holds ``config.json``; ``--resume`` goes on only with the same mesh
and settings (less the device, ``--deterministic`` and ``--allow-intersections``). The log,
``log.jsonl``, is one JSON line per iteration; a line cut by ``kill -9`` is dropped on reading.
"""
from __future__ import annotations

import json
from pathlib import Path

from .. import __version__
from ..config import DeformConfig
from ..io.atomic import atomic_write_bytes

__all__ = ["RunError", "CHECKPOINT", "CHECKPOINT_FORMAT", "RUN_FILE", "run_identity", "prepare_out", "read_checkpoint",
           "read_log", "write_log"]

CHECKPOINT = "checkpoint.pt"
RUN_FILE = "config.json"


class RunError(ValueError):
    """The run cannot start as asked (output folder, resume); one line saying what to do."""


def run_identity(cfg: DeformConfig, mesh_label: str) -> dict:
    """What ``config.json`` holds: the version, the mesh, the settings, and the units its numbers are in
    (λ of the normals in Geometry in Style's, cot α + cot β)."""
    return {"mideform": __version__, "mesh": mesh_label, "config": cfg.to_dict(), "units": {"normals_lambda": "cot"}}


def prepare_out(out: Path, identity: dict, resume: bool, device="cpu") -> dict | None:
    """Check the folder; return its checkpoint (``read_checkpoint``, its tensors on ``device``) if it
    should be resumed, else None."""
    run_file = out / RUN_FILE
    if out.exists() and not out.is_dir():
        raise RunError(f"--out {out} is a file; give a folder")
    if out.is_dir() and any(out.iterdir()):
        if not run_file.is_file():
            raise RunError(f"--out {out} is not empty and holds no mideform run; choose a new or empty folder")
        try:
            theirs = json.loads(run_file.read_text())
        except ValueError:
            raise RunError(f"{run_file} is unreadable; choose another --out") from None
        if not resume:
            raise RunError(f"--out {out} holds another run; pass --resume to continue it or choose another --out")
        ours_cfg = _comparable(identity["config"])
        # a setting added since that run was made counts as its declared default there
        theirs_cfg = _comparable(dict(DeformConfig().to_dict(), **theirs.get("config", {})))
        diff = sorted(k for k in set(ours_cfg) | set(theirs_cfg) if ours_cfg.get(k) != theirs_cfg.get(k))
        if theirs.get("mesh") != identity["mesh"]:
            diff.insert(0, "mesh")
        if diff:
            raise RunError(f"--resume: the run in {out} has other settings ({', '.join(diff)}); use the same ones or another --out")
        # read now: another format is one line before any model is loaded
        return read_checkpoint(out, device) if (out / CHECKPOINT).is_file() else None
    return None


_RESUMABLE_CHANGES = ("device", "deterministic", "allow_intersections")
CHECKPOINT_FORMAT = 2  # 2: the state's "parameter" and each best mesh's


def read_checkpoint(out: Path, device="cpu") -> dict:
    """The run's checkpoint, its tensors on ``device``; RunError (one line) for one of another format."""
    import torch

    ckpt = torch.load(out / CHECKPOINT, weights_only=True, map_location=device)
    if ckpt.get("format") != CHECKPOINT_FORMAT:
        raise RunError(f"{out / CHECKPOINT}: written by an earlier mideform (checkpoint format {ckpt.get('format')}, "
                       f"this one reads {CHECKPOINT_FORMAT}); delete the folder or give another --out")
    return ckpt


def _comparable(config: dict) -> dict:
    """A config as config.json holds it (lists, not tuples; one prompt as a list of one), less
    what a resumed run may change: the device (another machine), --deterministic and
    --allow-intersections (how it runs and what it writes, not what it optimises)."""
    try:
        config = DeformConfig(**config).to_dict()
    except TypeError:  # a setting this version does not know: compared as it is
        pass
    config = {k: v for k, v in config.items() if k not in _RESUMABLE_CHANGES}
    return json.loads(json.dumps(config))


def read_log(path: Path, keep_below: int) -> list[dict]:
    if not path.is_file():
        return []
    rows = []
    for line in path.read_text().splitlines():
        try:
            row = json.loads(line)
        except ValueError:  # a line cut by kill -9
            continue
        if row.get("iter", keep_below) < keep_below:
            rows.append(row)
    return rows


def write_log(path: Path, rows: list[dict]) -> None:
    atomic_write_bytes(path, "".join(json.dumps(r) + "\n" for r in rows).encode())

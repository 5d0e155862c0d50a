"""Sweeps: manifests, failures reported, resume, local processes, a Dask cluster, tables and plots."""
import csv

import pytest

from mideform.geometry.mesh import write_obj
from mideform.geometry.shapes import icosphere
from mideform.evaluate.sweep import ManifestError, read_manifest, sweep


@pytest.fixture
def folder(tmp_path):
    write_obj(tmp_path / "ball.obj", *icosphere(2))
    (tmp_path / "empty.obj").write_text("")
    return tmp_path


def write_yaml(folder, rows):
    import yaml

    path = folder / "manifest.yaml"
    path.write_text(yaml.safe_dump(rows))
    return path


TINY = {"preset": "tiny", "iters": 2}


def test_manifest_rows_and_problems(folder):
    path = write_yaml(folder, [
        {"mesh": "ball.obj", "prompt": "a cube", "options": TINY},
        {"mesh": "ball.obj", "prompt": "a cube", "options": dict(TINY, param="vertices")},
        {"mesh": "ball.obj", "prompt": "a cube", "options": TINY},
        {"mesh": "nope.obj", "prompt": "a cube"},
        {"mesh": "ball.obj", "prompt": "a cube", "options": {"itres": 3}},
    ])
    rows = read_manifest(path)
    assert [r.variant for r in rows[:2]] == ["default", "vertices"]
    assert [r.problem for r in rows] == [None, None, "duplicate of row 0", "mesh not found: nope.obj",
                                        "bad options: unknown option 'itres'"]
    with pytest.raises(ManifestError, match="not found"):
        read_manifest(folder / "missing.yaml")
    (folder / "bad.yaml").write_text("- [unclosed")
    with pytest.raises(ManifestError, match="YAML"):
        read_manifest(folder / "bad.yaml")


def test_sweep_tables_resume_and_failures(folder):
    path = folder / "manifest.csv"
    with open(path, "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["mesh", "prompt", "base_prompt", "options"])
        w.writerow(["ball.obj", "a cube", "a sphere", "preset=tiny;iters=2"])
        w.writerow(["ball.obj", "a cone", "", "preset=tiny;iters=2;vc=false"])
        w.writerow(["ball.obj", "a cube", "a sphere", "preset=tiny;iters=2;param=vertices"])
        w.writerow(["empty.obj", "a cube", "", "preset=tiny;iters=2"])  # fails inside the run
    log = []
    out = sweep(path, folder / "out", eval_encoder="tiny", log=log.append)
    status = {r["row"]: r["status"] for r in out["rows"]}
    assert status[0] == status[1] == status[2] == "ok"
    assert status[3].startswith("failed:") and "empty" in status[3]
    assert {v["variant"] for v in out["variants"]} == {"default", "no-vc", "vertices"}
    for v in out["variants"]:
        assert 0.0 <= v["r_precision_top1"] <= 1.0 and v["self_intersection_faces_%"] >= 0
    for name in ("table.csv", "table.md", "variants.csv", "variants.md", "plots/variants.png"):
        assert (folder / "out" / name).is_file(), name
    assert len(list((folder / "out" / "plots").glob("losses_*.png"))) == 3
    # a second sweep redoes nothing that finished
    log.clear()
    sweep(path, folder / "out", eval_encoder="tiny", log=log.append)
    assert sum("skipped (done before)" in m for m in log) == 3


def test_dask_local_cluster_and_unreachable_scheduler(folder):
    from dask.distributed import Client, LocalCluster

    path = write_yaml(folder, [{"mesh": "ball.obj", "prompt": "a cube", "options": TINY}])
    with LocalCluster(n_workers=1, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        out = sweep(path, folder / "dask", scheduler=client, eval_encoder="tiny", log=lambda m: None)
    assert out["rows"][0]["status"] == "ok"
    log = []
    out = sweep(path, folder / "fallback", scheduler="tcp://127.0.0.1:9", eval_encoder="tiny", log=log.append)
    assert any("unreachable" in m for m in log) and out["rows"][0]["status"] == "ok"


def test_local_worker_processes(folder):
    path = write_yaml(folder, [{"mesh": "ball.obj", "prompt": "a cube", "options": TINY},
                               {"mesh": "ball.obj", "prompt": "a cone", "options": TINY}])
    out = sweep(path, folder / "procs", workers=2, eval_encoder="tiny", log=lambda m: None)
    assert [r["status"] for r in out["rows"]] == ["ok", "ok"]

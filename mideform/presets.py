"""The presets: named sets of settings on top of ``DeformConfig``'s defaults, and what each is for."""

__all__ = ["PRESETS", "PRESET_USES"]

PRESET_USES = {  # what each preset is for (the presets table)
    "cpu": "the default: a CPU, in minutes to an hour",
    "paper": "the reference's settings and image formation (real CLIP; hours on a CPU)",
    "demo": "the bundled encoder on a small mesh in minutes on 2 cores, offline",
    "tiny": "tests and notebooks (seconds)",
    "geometry-in-style": "Geometry in Style's settings: normals, cascaded IF score distillation (a GPU and the IF weights)",
}

PRESETS: dict[str, dict] = {
    # CPU default: cheap enough for a laptop (see README for the per-iteration cost)
    "cpu": {},
    # the paper's reference settings (hours on a CPU)
    "paper": dict(iters=2500, views=25, res=512, spp=8, alpha=0.5, aug_loc=True, light="cosine", tone="linear",
                  background="screen", scene="reference", recentre=True, fov="reference", vc_stride=8, vc_views=0,
                  token_grid="reference",
                  vc_every=1, vc_max_vertices=0, snapshot_every=250, checkpoint_every=50),
    # demo: the bundled encoder on a ~1k-face mesh in a few minutes on 2 cores (README's main job)
    "demo": dict(encoder="bundled", cameras="framed", iters=200, views=6, res=128, spp=4, lr=0.02, lr_decay=0.5, vc_stride=8,
                 vc_views=2, vc_every=2, beta=0.25, flip_views=0.5, snapshot_every=25, checkpoint_every=25),
    # tiny: end-to-end checks and notebooks in CI (seconds)
    "tiny": dict(iters=4, views=2, res=32, spp=2, vc_stride=8, vc_every=1, snapshot_every=2, checkpoint_every=2,
                 encoder="tiny"),
    # Geometry in Style (CVPR 2025) as its confg-base.json and deform_with_csd_dARAP.py run it (docs/method.md)
    "geometry-in-style": dict(guidance="sds", diffusion="if", diffusion_stage2="if", param="normals", normals_lambda=8.0, normals_local_step="gis",
                              normals_centring="rescale", iters=2500, lr=0.002, sds_passes=2, w_sds=100.0, alpha=0.0,
                              w_clip=0.0, w_delta=0.0, beta=0.0, views=8, res=512, spp=4, cameras="reference", dist_max=3.0, elev_beta=1.0, fov_min=60.0,
                              fov_max=60.0, fov="reference", background="white", scene="reference", light="cosine",
                              tone="linear", recentre=True, guidance_scale=100.0, cfg_form="gis", guidance_res=224,
                              stage2_weight="0.0>0.2:1000; 0.2>0.3:750", snapshot_every=250, checkpoint_every=50),
}

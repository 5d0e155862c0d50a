"""A loaded diffusion model as score distillation uses it: its UNet's noise prediction, its noise
schedule, and for Stable Diffusion the VAE that takes a render into its latent space.

``load_score_model(spec, device)`` checks the folder (``models``), then loads the UNet
(fp16 on CUDA, fp32 on the CPU), a ``DDPMScheduler`` made ``from_config`` of the pipeline's own
(Stable Diffusion folders ship PNDM; score distillation needs only ᾱ and ``add_noise``) and the
VAE. Text encoders are not loaded here: prompts are encoded once by ``prompt_embeddings``.

A v-prediction model (Stable Diffusion 2.x at 768²) is converted to ε: ε = √ᾱ_t·v + √(1 − ᾱ_t)·x_t.
``offload``: "model" or "sequential" puts the UNet (and VAE) under accelerate's CPU offload hooks
(``enable_model_cpu_offload`` / ``enable_sequential_cpu_offload`` do this for a whole pipeline;
here the pipeline is not built, so the hooks go on the modules themselves), which needs CUDA.
"""
from __future__ import annotations

import contextlib
from dataclasses import dataclass

import torch

from .models import OFFLOAD, DiffusionError, ModelSpec, check_folder, resolve_folder
from ..hub import first_line

__all__ = ["ScoreModel", "load_score_model", "OFFLOAD", "INPUT_SIZE"]

INPUT_SIZE = {"if1": 64, "if2": 256, "sd": 512}  # the image each model is shown (SD: before its VAE)


def quiet_diffusers() -> None:
    """No progress bars or warnings of diffusers and transformers while loading (mideform prints its own lines)."""
    from diffusers.utils import logging as dlog
    from transformers.utils import logging as tlog

    dlog.set_verbosity_error()
    dlog.disable_progress_bar()
    tlog.set_verbosity_error()
    tlog.disable_progress_bar()


@dataclass
class ScoreModel:
    """kind : "if1", "if2" or "sd"; unet, scheduler (DDPMScheduler), vae (SD only, else None);
    folder : where it was loaded from; dtype : the UNet's weights' dtype; size : its input side."""

    kind: str
    unet: object
    scheduler: object
    vae: object
    folder: str
    dtype: torch.dtype
    device: torch.device
    size: int
    hooks: tuple = ()  # accelerate's offload hooks (--diffusion-offload model): released after each use

    def __post_init__(self):
        self.alphas_cumprod = self.scheduler.alphas_cumprod.to(self.device)
        self.num_train_timesteps = int(self.scheduler.config.num_train_timesteps)
        self.v_prediction = self.scheduler.config.get("prediction_type", "epsilon") == "v_prediction"
        self.channels = 4 if self.kind == "sd" else 3

    def add_noise(self, x0: torch.Tensor, noise: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        return self.scheduler.add_noise(x0, noise, t)

    @torch.no_grad()
    def predict(self, x_t: torch.Tensor, t: torch.Tensor, embeddings: torch.Tensor,
                class_labels: torch.Tensor | None = None) -> torch.Tensor:
        """ε_θ (2B,C,H,W), float32, for the UNet's input x_t (2B,C',H,W) at t (2B,) (class labels for stage II)."""
        with self._no_class_embedding():
            out = self.unet(x_t.to(self.device, self.dtype), t.to(self.device),
                            encoder_hidden_states=embeddings.to(self.device, self.dtype),
                            class_labels=None if class_labels is None else class_labels.to(self.device),
                            return_dict=False)[0].float()
        self.release()
        if self.v_prediction:
            C = self.channels
            a = self.alphas_cumprod[t].float().view(-1, 1, 1, 1)
            eps = a.sqrt() * out[:, :C] + (1 - a).sqrt() * x_t[:, :C].float()
            out = torch.cat([eps, out[:, C:]], dim=1)
        return out

    @contextlib.contextmanager
    def _no_class_embedding(self):
        """Stage I runs without its class embedding, as Geometry in Style calls it."""
        if self.kind != "if1" or getattr(self.unet, "class_embedding", None) is None:
            yield
            return
        saved, self.unet.class_embedding = self.unet.class_embedding, None
        try:
            yield
        finally:
            self.unet.class_embedding = saved

    def release(self) -> None:
        """With model offload, the weights back to the CPU until their next use (accelerate's hooks
        move them in on the next forward); without, nothing."""
        for hook in self.hooks:
            hook.offload()


def load_score_model(spec: ModelSpec, device: str = "cpu", offload: str = "none", folder=None) -> ScoreModel:
    """The UNet, scheduler (and VAE) of ``spec``; DiffusionError (one line) if unusable. folder :
    the model's folder when ``resolve_folder`` and ``check_folder`` have been through it already."""
    from diffusers import AutoencoderKL, DDPMScheduler, UNet2DConditionModel

    check_offload(offload, device)
    if folder is None:
        folder = resolve_folder(spec)
        check_folder(folder, spec)
    quiet_diffusers()
    dev = torch.device(device)
    dtype = torch.float16 if dev.type == "cuda" else torch.float32
    try:
        unet = UNet2DConditionModel.from_pretrained(folder, subfolder="unet", dtype=dtype,
                                                    variant=weights_variant(folder / "unet", dtype))
        scheduler = DDPMScheduler.from_config(DDPMScheduler.load_config(folder, subfolder="scheduler"))
        vae = (AutoencoderKL.from_pretrained(folder, subfolder="vae", dtype=dtype,
                                             variant=weights_variant(folder / "vae", dtype))
               if spec.kind == "sd" else None)
    except (OSError, ValueError) as exc:
        raise DiffusionError(f"{folder}: {first_line(exc)}") from None
    modules = [m for m in (unet, vae) if m is not None]
    for m in modules:
        m.eval().requires_grad_(False)
    hooks = ()
    if offload == "none":
        for m in modules:
            m.to(dev)
    else:
        hooks = _offload(modules, offload, dev)
    dtype = next(unet.parameters()).dtype  # what it loaded as, whatever this diffusers made of the request
    size = INPUT_SIZE[spec.kind]
    if vae is not None:  # SD 2.x at 768: the latent's side times the VAE's factor
        size = int(unet.config.sample_size) * 2 ** (len(vae.config.block_out_channels) - 1)
    return ScoreModel(spec.kind, unet, scheduler, vae, str(folder), dtype, dev, size, hooks)


def check_offload(offload: str, device: str) -> None:
    """--diffusion-offload's refusals, before anything is loaded."""
    if offload not in OFFLOAD:
        raise DiffusionError(f"--diffusion-offload {offload}: choose one of {', '.join(OFFLOAD)}")
    if offload != "none" and device != "cuda":
        raise DiffusionError(f"--diffusion-offload {offload} moves weights between the CPU and a GPU; this run is on {device}")


def weights_variant(folder, dtype) -> str | None:
    """"fp16" where a component's folder has fp16 weight files and they are wanted (fp16 weights) or
    the only ones (IF repositories can be downloaded with only their fp16 files); else None."""
    from pathlib import Path

    files = [f.name for f in Path(folder).glob("*") if f.suffix in (".safetensors", ".bin")]
    fp16 = [f for f in files if ".fp16." in f]
    return "fp16" if fp16 and (dtype == torch.float16 or len(fp16) == len(files)) else None


def _offload(modules, how: str, device: torch.device) -> tuple:
    """accelerate's hooks on the modules: per layer (sequential), or per model, whose hooks the model
    releases after each use."""
    try:
        from accelerate import cpu_offload, cpu_offload_with_hook
    except ImportError:
        raise DiffusionError("--diffusion-offload needs accelerate: pip install 'mideform[diffusion]'") from None
    hooks = []
    for m in modules:
        if how == "sequential":
            cpu_offload(m, execution_device=device)
        else:
            hooks.append(cpu_offload_with_hook(m, execution_device=device)[1])
    return tuple(hooks)

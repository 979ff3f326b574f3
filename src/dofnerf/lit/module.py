"""The LightningModule: a backbone, and for DoF-NeRF the DoF plug-in (lens parameters + scatter head).

Training uses manual optimisation so that one step can be timed in parts (field / scatter / optimiser)
and so that the batch, the learning rate and the random seed of every step are pure functions of the
global step: a run resumed from a checkpoint continues exactly where it stopped, in the right phase.
"""

from __future__ import annotations

import math
import time
from contextlib import contextmanager
from typing import Any, Iterable, Iterator, Optional

import lightning as L
import torch
import torch.nn.functional as F
from torch import Tensor

from dofnerf.api import Backbone, RenderOutput, SceneInfo
from dofnerf.config import instantiate
from dofnerf.dof.head import ScatterHead, k_factor_for_units, lens_disparity
from dofnerf.dof.init import pair_max_radius
from dofnerf.dof.lazy_adam import LazyAdam
from dofnerf.dof.lens import LensParams
from dofnerf.dof.schedule import JOINT, PRETRAIN, field_base_lr, joint_step, lr_at, phase_at
from dofnerf.errors import DofnerfError
from dofnerf.lit.ema import ParameterEMA

#: Step seeds: torch's RNG is re-seeded at every step from (seed, step) so that stochastic sampling
#: (stratified jitter, noise) is identical after a resume.
_STEP_SEED_STRIDE = 1_000_003
#: Smallest batch MSE turned into a progress-bar PSNR: guards log10(0) for a perfectly fitted batch
#: (the PSNR shown is then capped at 100 dB).
TRAIN_PSNR_MIN_MSE = 1e-10


def seed_step_rng(seed: int, device: torch.device) -> None:
    """Seed the global generators that a training step draws from (sample jitter, occupancy jitter):
    the CPU generator, and the current CUDA device's when training there, so a resumed run draws the
    same numbers. ``torch.manual_seed`` does the same but also queues a lazy seeding of every CUDA
    device with a captured stack trace, about 0.1 ms per call on a CPU run of a CUDA build."""
    torch.default_generator.manual_seed(seed)
    if device.type == "cuda":
        torch.cuda.manual_seed(seed)


def batch_psnr(mse: float) -> float:
    """PSNR (dB) of a batch MSE for the progress bar, capped at 100 dB (see TRAIN_PSNR_MIN_MSE)."""
    return -10.0 * math.log10(max(float(mse), TRAIN_PSNR_MIN_MSE))


#: Where in the joint phase the scatter cost probe runs (fractions of its length), and how many paired
#: with / without repeats it times at each (metrics.json reports the median ratio over all of them).
PROBE_FRACTIONS = (0.1, 0.3, 0.5, 0.7, 0.9)
PROBE_REPEATS = 7


class NonFiniteError(DofnerfError):
    """Raised by the watchdog on the first non-finite loss or gradient."""


#: Adam's settings where neither the backbone (``Backbone.adam_defaults``) nor the config says otherwise
#: (NeRF's; the lens group always uses them).
FRAMEWORK_ADAM: dict[str, Any] = {"betas": (0.9, 0.999), "eps": 1e-8}


def backbone_adam_settings(backbone: Backbone, train: dict) -> dict[str, Any]:
    """Adam betas and eps of the backbone's groups: ``train.adam_betas`` / ``train.adam_eps`` where set,
    else the backbone's ``adam_defaults()``, else :data:`FRAMEWORK_ADAM`."""
    settings = {**FRAMEWORK_ADAM, **(getattr(backbone, "adam_defaults", dict)() or {})}
    if train.get("adam_betas") is not None:
        settings["betas"] = train["adam_betas"]
    if train.get("adam_eps") is not None:
        settings["eps"] = float(train["adam_eps"])
    settings["betas"] = tuple(float(b) for b in settings["betas"])
    return settings


def _fused_adam_supported(groups: list[dict]) -> bool:
    """Whether Adam's fused kernel (one pass over all parameters; same update as the per-tensor loop,
    about 2x cheaper on CPU for the grid backbone's many small tensors) applies: floating-point
    parameters on CPU or CUDA."""
    params = [p for g in groups for p in g["params"]]
    return bool(params) and all(p.device.type in ("cpu", "cuda") and p.is_floating_point() for p in params)


def first_nonfinite(named: Iterable[tuple[str, Tensor]]) -> Optional[str]:
    """Name of the first tensor holding a NaN or an infinity, or None when all are finite.

    Fast path: one sum per tensor and one finiteness test of their total (a NaN or an infinity anywhere
    makes the total non-finite). Only when the total is non-finite are the tensors checked one by one,
    element-wise, so finite values whose sum overflows float range are not reported.
    """
    named = list(named)
    if not named:
        return None
    total = torch.stack([t.detach().sum(dtype=torch.float32) for _, t in named]).sum()
    if bool(torch.isfinite(total)):
        return None
    for name, tensor in named:
        if not bool(torch.isfinite(tensor).all()):
            return name
    return None


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class DofNerfModule(L.LightningModule):
    """Train a backbone, optionally with the DoF plug-in.

    Args:
        cfg: the resolved run config (plain dict): keys backbone, method, lens, train, watchdog, seed.
        scene_info: passed to the backbone's constructor.
        num_images: number of images (lens parameters are per image).
        identity: the run's ``{"config_hash", "config"}``, saved in checkpoints.
        lens_group_of_image: (num_images,) lens group of every image (images of a group share K; see
            :mod:`dofnerf.dof.estimate`); None: one group per image.
    """

    def __init__(self, cfg: dict, scene_info: SceneInfo, num_images: int, *, identity: Optional[dict] = None,
                 lens_group_of_image: Optional[list[int]] = None) -> None:
        super().__init__()
        self.cfg = cfg
        # {"config_hash", "config"} of the run (lit/run.py): saved in every checkpoint, so that a resume
        # can tell a checkpoint of another configuration
        self.identity = identity
        self.scene_info = scene_info
        self.backbone: Backbone = instantiate(_as_node(cfg["backbone"]), "backbone", scene_info=scene_info)
        if not isinstance(self.backbone, Backbone):
            raise DofnerfError(
                f"backbone {cfg['backbone'].get('_target_')} is not a dofnerf.api.Backbone subclass"
            )
        method = cfg["method"]
        self.use_dof = bool(method["dof"])
        self.lens: Optional[LensParams] = None
        self.head: Optional[ScatterHead] = None
        if self.use_dof:
            lens_cfg = cfg["lens"]
            init_K, init_focus = initial_lens_values(lens_cfg, method["units"], scene_info.ndc_near)
            self.lens = LensParams(
                num_images,
                init_K=init_K,
                init_focus_disparity=init_focus,
                learn_aperture=bool(lens_cfg["learn_aperture"]),
                learn_focus=bool(lens_cfg["learn_focus"]),
                k_factor=k_factor_for_units(method["units"]),
                # runs saved before the key existed were trained with softplus (their raw_K is softplus's)
                aperture_param=str(lens_cfg.get("aperture_param", "softplus")),
                group_of_image=lens_group_of_image,
                focus_param=str(lens_cfg.get("focus_param", "softplus")),
            )
            self.head = ScatterHead(
                gamma=float(method["gamma"]),
                units=method["units"],
                scatter_coarse=bool(method["scatter_coarse"]),
                in_focus_radius_px=float(method["in_focus_radius_px"]),
                ndc_near=scene_info.ndc_near,
            )
        # persisted so that a resumed run does not redo the data-driven lens initialisation
        self.register_buffer("lens_initialised", torch.tensor(False))
        # train.ema_decay: averages of the backbone's parameters that every evaluation reads (lit/ema.py)
        ema_decay = cfg["train"].get("ema_decay")
        self.parameter_ema: Optional[ParameterEMA] = (
            ParameterEMA(self._averaged_parameters(), float(ema_decay)) if ema_decay is not None else None
        )
        self.automatic_optimization = False
        self.timings: dict[str, list[float]] = {}
        self.scatter_skipped = 0
        self.scatter_ran = 0
        self.in_focus_ray_steps = 0
        self.lens_init_report: Optional[dict] = None
        self._probe_inputs = None

    # ------------------------------------------------------------------------------------------------
    # optimiser: one param group per named group of the backbone, plus "lens"
    def configure_optimizers(self):
        train = self.cfg["train"]
        default_lrs = getattr(self.backbone, "default_lrs", lambda: {})() or {}
        group_lr = dict(train.get("group_lr") or {})
        groups = []
        for name, params in self.backbone.param_groups().items():
            params = [p for p in params if p.requires_grad]
            if params:
                lr = float(group_lr.get(name, default_lrs.get(name, train["lr"])))
                groups.append({"params": params, "name": name, "base_lr": lr})
        if self.lens is not None:
            lens_params = self.lens.param_groups()["lens"]
            if lens_params:
                groups.append({"params": lens_params, "name": "lens", "base_lr": float(self.cfg["lens"]["lr"])})
        backbone_adam = backbone_adam_settings(self.backbone, train)
        for g in groups:
            g["lr"] = g["base_lr"]
            if g["name"] != "lens":
                g.update(backbone_adam)
        lens_groups = [g for g in groups if g["name"] == "lens"]
        if lens_groups and str(self.cfg["lens"].get("optimizer", "adam")) == "lazy_adam":
            # the lens gets its own optimiser: each image's entries move only on the steps that draw it
            field_groups = [g for g in groups if g["name"] != "lens"]
            return [torch.optim.Adam(field_groups, fused=_fused_adam_supported(field_groups), **FRAMEWORK_ADAM),
                    LazyAdam(lens_groups, **FRAMEWORK_ADAM)]
        return torch.optim.Adam(groups, fused=_fused_adam_supported(groups), **FRAMEWORK_ADAM)

    def _optimizer_list(self) -> list:
        """The step's optimisers (Lightning's wrappers): one, or the field's and the lens's."""
        optimizers = self.optimizers()
        return list(optimizers) if isinstance(optimizers, (list, tuple)) else [optimizers]

    def _set_learning_rates(self, optimizers: list, step: int) -> dict[str, float]:
        train = self.cfg["train"]
        pre = int(train["pretrain_steps"])
        field_scale = field_base_lr(step, pre, lr=train["lr"], joint_lr=train.get("joint_lr"), dof=self.use_dof) / float(
            train["lr"]
        )
        lrs = {}
        for g in (g for optimizer in optimizers for g in optimizer.param_groups):
            if g["name"] == "lens":
                g["lr"] = g["base_lr"]  # lens lr: constant
            else:
                g["lr"] = lr_at(
                    step,
                    base_lr=g["base_lr"] * field_scale,
                    decay_steps=int(train["lr_decay_steps"]),
                    decay_factor=float(train["lr_decay_factor"]),
                )
            lrs[g["name"]] = g["lr"]
        return lrs

    # ------------------------------------------------------------------------------------------------
    @property
    def datamodule(self):
        return self.trainer.datamodule

    def phase(self, step: Optional[int] = None) -> str:
        step = self.global_step if step is None else step
        return phase_at(step, int(self.cfg["train"]["pretrain_steps"]), dof=self.use_dof)

    def _record(self, name: str, value: float) -> None:
        self.timings.setdefault(name, []).append(value)

    def training_step(self, batch: Any, batch_idx: int) -> Tensor:
        step = int(self.global_step)
        seed_step_rng(int(self.cfg["seed"]) * _STEP_SEED_STRIDE + step, self.device)
        optimizers = self._optimizer_list()
        raw_optimizers = [o.optimizer if hasattr(o, "optimizer") else o for o in optimizers]
        phase = self.phase(step)
        if phase == JOINT and not bool(self.lens_initialised):
            self.initialise_lens()
        lrs = self._set_learning_rates(raw_optimizers, step)
        if self.backbone.on_train_step(step) and self.parameter_ema is not None:
            # the backbone rewrote its parameters (an upsampling): the averages restart from them
            self.parameter_ema.reset(self._averaged_tensors())
        device = self.device

        _sync(device)
        t0 = time.perf_counter()
        loss, parts, psnr_value, label = self._loss(step, phase, device)
        _sync(device)
        t2 = time.perf_counter()
        for optimizer in optimizers:
            optimizer.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        _sync(device)
        t3 = time.perf_counter()
        self._watchdog(step, loss, parts)
        clip = self.cfg["train"].get("grad_clip")
        if clip:
            torch.nn.utils.clip_grad_norm_(self.parameters(), float(clip))
        optimizers[0].step()
        for raw in raw_optimizers[1:]:
            # the lens optimiser steps unwrapped: Lightning counts every wrapped optimiser step as a global
            # step, and the schedule is a function of the global step (one per training step)
            raw.step()
        if self.parameter_ema is not None:
            self.parameter_ema.update(self._averaged_tensors())
        _sync(device)
        t4 = time.perf_counter()
        self._record(f"{label}_forward_ms", (t2 - t0) * 1e3)
        self._record(f"{label}_backward_ms", (t3 - t2) * 1e3)
        self._record(f"{label}_optimizer_ms", (t4 - t3) * 1e3)
        self._record(f"{label}_step_ms", (t4 - t0) * 1e3)
        if self._probe_inputs is not None:
            self._maybe_probe_cost(step, *self._probe_inputs)
            self._probe_inputs = None

        if self._logs_this_step():
            self.log("loss", loss.detach(), prog_bar=True, on_step=True)
            self.log("train_psnr", psnr_value, prog_bar=True, on_step=True)
            self.log("phase", float(phase == JOINT), prog_bar=False, on_step=True)
            for name, value in lrs.items():
                self.log(f"lr/{name}", value, on_step=True)
            for name, value in parts.items():
                self.log(f"loss/{name}", value.detach(), on_step=True)
            if self.lens is not None:
                self.log("lens/K_mean", self.lens.K().mean(), on_step=True)
        return loss.detach()

    # ------------------------------------------------------------------------------------------------
    # parameter averages (train.ema_decay)
    def _averaged_parameters(self) -> list[tuple[str, torch.nn.Parameter]]:
        """The backbone's trained parameters, in a fixed order (the lens is not averaged)."""
        return [(name, p) for name, p in self.backbone.named_parameters() if p.requires_grad]

    def _averaged_tensors(self) -> list[torch.nn.Parameter]:
        """:meth:`_averaged_parameters` without the names, in the order of ``parameter_ema``'s buffers."""
        return [p for _, p in self._averaged_parameters()]

    @contextmanager
    def averaged_weights(self) -> Iterator[None]:
        """Within the block the backbone holds the parameter averages, if the run keeps them."""
        if self.parameter_ema is None:
            yield
            return
        with self.parameter_ema.applied(self._averaged_tensors()):
            yield

    def apply_averaged_weights(self) -> None:
        """Overwrite the backbone's parameters with their averages (after training, and when a saved
        run is loaded for evaluation or rendering); no-op without ``train.ema_decay``."""
        if self.parameter_ema is not None:
            self.parameter_ema.copy_to(self._averaged_tensors())

    def _logs_this_step(self) -> bool:
        """Whether the loggers write this step (trainer.log_every_n_steps): ``self.log`` costs about
        1 ms a call on CPU (8 calls = 10% of a small step), so values are logged only when written."""
        try:
            return bool(self.trainer._logger_connector.should_update_logs)
        except (AttributeError, RuntimeError):  # no trainer attached (unit use) or another Lightning
            return True

    # ------------------------------------------------------------------------------------------------
    def _loss(self, step: int, phase: str, device: torch.device) -> tuple[Tensor, dict[str, Tensor], float, str]:
        """The step's loss: (total, named parts, batch PSNR, timing label: pretrain | joint | joint_rays)."""
        dm = self.datamodule
        label = phase
        batch = None
        lens_patch, lens_part = None, None
        if phase == JOINT:
            js = joint_step(step, int(self.cfg["train"]["pretrain_steps"]))
            batch = dm.patch_sampler.sample(js)
            in_focus = self.in_focus_images_for_rays(int(batch["image_index"]))
            if in_focus is not None:
                # the drawn image is in focus: its scattered patch would equal the plain render, so
                # the field trains on random rays of the in-focus images instead (decorrelated, as in
                # the pretrain phase); every in_focus_patch_every-th such step the patch still gives
                # the lens (only) a gradient, so an image can leave focus if its data says so
                every = int(self.cfg["method"].get("in_focus_patch_every", 0))
                lens_patch = batch if every > 0 and js % every == 0 else None
                batch = dm.ray_sampler.sample(step, image_ids=in_focus)
                label = "joint_rays"
                self.in_focus_ray_steps += 1
        if label != JOINT:
            if batch is None:
                batch = dm.ray_sampler.sample(step)
            rays = batch["rays"].to(device)
            target = batch["rgb"].to(device)
            t0 = time.perf_counter()
            out = self.backbone(rays, training=True)
            _sync(device)
            self._record(f"{label}_field_forward_ms", (time.perf_counter() - t0) * 1e3)
            predictions = out.supervised_rgbs()
            lens_part = self._lens_only_patch_loss(lens_patch, device) if lens_patch is not None else None
        else:
            rays = batch["rays"].to(device)
            target = batch["rgb"].to(device)  # (P, P, 3)
            P_h, P_w = target.shape[0], target.shape[1]
            t0 = time.perf_counter()
            out = self.backbone(rays, training=True)
            _sync(device)
            t1 = time.perf_counter()
            predictions, ran = self.scatter_patch(out, int(batch["image_index"]), P_h, P_w)
            _sync(device)
            t2 = time.perf_counter()
            self._record("joint_field_forward_ms", (t1 - t0) * 1e3)
            self._record("joint_scatter_forward_ms", (t2 - t1) * 1e3)
            self.scatter_ran += int(ran)
            self.scatter_skipped += int(not ran)
            target = target.reshape(-1, 3)
            predictions = {k: v.reshape(-1, 3) for k, v in predictions.items()}
            self._probe_inputs = (batch, target)
        parts = {name: F.mse_loss(pred, target) for name, pred in predictions.items()}
        if lens_part is not None:
            parts["lens_patch"] = lens_part
        extra_batch = dict(batch)
        extra_batch.update(self._required_batch(step, device))
        for name, value in self.backbone.extra_losses(out, extra_batch, step=step).items():
            parts[name] = value
        loss = sum(parts.values())
        with torch.no_grad():
            mse = float(parts["rgb"].detach())
            psnr_value = batch_psnr(mse)
        return loss, parts, psnr_value, label

    def in_focus_images_for_rays(self, image_index: int) -> Optional[Tensor]:
        """The (K,) in-focus training images whose random rays replace a joint step's patch of
        ``image_index``, or None when that image is not in focus (the step uses its patch).

        An image is in focus when its largest possible radius, K_i max |d - d_F,i| over the scene's
        disparity range, is below ``method.in_focus_radius_px``; off with
        ``method.in_focus_images_as_rays=false``.
        """
        method = self.cfg["method"]
        if self.lens is None or not bool(method.get("in_focus_images_as_rays", False)):
            return None
        train_ids = self.datamodule.scene.train_ids.to(torch.int64)  # CPU, as max_radius_px and the samplers
        in_focus = train_ids[self.max_radius_px()[train_ids] < float(method["in_focus_radius_px"])]
        if not bool((in_focus == image_index).any()):
            return None
        return in_focus

    def _lens_only_patch_loss(self, batch: dict, device: torch.device) -> Tensor:
        """MSE of an in-focus image's scattered patch with the field detached: a gradient for that
        image's K and focus only (through the head's in-focus path), none for the field."""
        rays = batch["rays"].to(device)
        target = batch["rgb"].to(device)
        with torch.no_grad():
            out = self.backbone(rays, training=True)
        predictions, _ = self.scatter_patch(out, int(batch["image_index"]), target.shape[0], target.shape[1])
        return sum(F.mse_loss(pred, target) for pred in predictions.values())

    @torch.no_grad()
    def max_radius_px(self) -> Tensor:
        """(N,) largest |defocus radius| (pixels) each image's lens can give over the scene's
        disparity range (NDC: [0, 1 / ndc_near]; metric: [1 / far, 1 / near])."""
        assert self.lens is not None and self.head is not None
        info = self.scene_info
        if info.ndc:
            lo, hi = 0.0, 1.0 / float(info.ndc_near)
        else:
            lo, hi = 1.0 / float(info.far), 1.0 / float(info.near)  # the loaders reject bounds <= 0
        bounds = lens_disparity(torch.tensor([lo, hi]), units=self.head.units, ndc_near=float(info.ndc_near))
        lens_pairs = torch.stack([self.lens.K().float().cpu(), self.lens.focus_disparity().float().cpu()], dim=1)
        return pair_max_radius(bounds, lens_pairs)

    def _required_batch(self, step: int, device: torch.device) -> dict:
        """Batch entries the backbone declares in ``required_batch_keys`` (e.g. DS-NeRF's sparse depth)."""
        extra = {}
        for key in getattr(self.backbone, "required_batch_keys", ()):
            if key == "sparse_depth":
                sampler = self.datamodule.sparse_sampler
                if sampler is None:
                    raise DofnerfError(
                        "this backbone needs sparse depth but the scene has none: run dofnerf-colmap on the "
                        "scene, or set data.sparse_points=groundtruth for a built-in scene"
                    )
                sparse = sampler.sample(step)
                sparse["rays"] = sparse["rays"].to(device)
                extra[key] = {k: (v.to(device) if isinstance(v, Tensor) else v) for k, v in sparse.items()}
            else:
                raise DofnerfError(f"backbone requires batch key {key!r}, which the data layer does not provide")
        return extra

    def scatter_patch(self, out: RenderOutput, image_index: int, height: int, width: int):
        """Blur the rendered patch of one image with its lens; returns (colours, whether scatter ran)."""
        assert self.head is not None and self.lens is not None
        colours = {k: v.reshape(1, height, width, 3) for k, v in out.supervised_rgbs().items()}
        disparity = out.disparity.reshape(1, height, width)
        index = torch.tensor([image_index], device=disparity.device)
        K = self.lens.K(index)
        focus = self.lens.focus_disparity(index)
        blurred, _, ran = self.head(colours, disparity, K, focus)
        return {k: v[0] for k, v in blurred.items()}, ran

    # ------------------------------------------------------------------------------------------------
    def _maybe_probe_cost(self, step: int, batch: dict, target: Tensor) -> None:
        """At a few joint steps, time the same step with and without the scatter (a ratio in one run)."""
        train = self.cfg["train"]
        joint_steps = int(train["steps"]) - int(train["pretrain_steps"])
        probe_at = {int(train["pretrain_steps"]) + int(joint_steps * f) for f in PROBE_FRACTIONS}
        if step not in probe_at:
            return
        device = self.device
        rays = batch["rays"].to(device)
        P = int(round(math.sqrt(len(rays))))
        with_ms, without_ms = [], []
        for _ in range(PROBE_REPEATS):
            for use_scatter, bucket in ((True, with_ms), (False, without_ms)):
                _sync(device)
                t0 = time.perf_counter()
                o = self.backbone(rays, training=True)
                if use_scatter:
                    preds, _ = self.scatter_patch(o, int(batch["image_index"]), P, P)
                    preds = {k: v.reshape(-1, 3) for k, v in preds.items()}
                else:
                    preds = o.supervised_rgbs()
                loss = sum(F.mse_loss(p, target) for p in preds.values())
                grads = torch.autograd.grad(loss, [p for p in self.parameters() if p.requires_grad], allow_unused=True)
                del grads
                _sync(device)
                bucket.append((time.perf_counter() - t0) * 1e3)
        self._record("probe_with_scatter_ms", float(torch.tensor(with_ms).median()))
        self._record("probe_without_scatter_ms", float(torch.tensor(without_ms).median()))

    # ------------------------------------------------------------------------------------------------
    def _watchdog(self, step: int, loss: Tensor, parts: dict[str, Tensor]) -> None:
        if not self.cfg.get("watchdog", {}).get("enabled", True):
            return
        bad = None
        if not torch.isfinite(loss):
            names = [k for k, v in parts.items() if not torch.isfinite(v)]
            bad = f"loss ({', '.join(names) or 'total'}) = {float(loss)}"
        else:
            name = first_nonfinite((n, p.grad) for n, p in self.named_parameters() if p.grad is not None)
            if name is not None:
                bad = f"gradient of {name}"
        if bad is None:
            return
        path = None
        if self.trainer is not None and getattr(self.trainer, "default_root_dir", None):
            from pathlib import Path

            path = Path(self.trainer.default_root_dir) / "checkpoints" / f"debug-nonfinite-step{step}.ckpt"
            try:
                self.trainer.save_checkpoint(str(path))
            except Exception:  # noqa: BLE001 - the error message below matters more
                path = None
        where = f"; debug checkpoint: {path}" if path else ""
        raise NonFiniteError(f"non-finite value at step {step}: {bad}{where} (set watchdog.enabled=false to disable)")

    # ------------------------------------------------------------------------------------------------
    @torch.no_grad()
    def initialise_lens(self) -> None:
        """Start of the joint phase: estimate K per lens group and focus per image from the pretrained
        field (lens.init=data, :func:`dofnerf.dof.estimate.estimate_lenses`), else keep the constants.
        Runs once; the flag is saved in checkpoints."""
        assert self.lens is not None
        self.lens_initialised.fill_(True)
        if self.cfg["lens"]["init"] == "truth":
            self._initialise_lens_from_truth()
            return
        if self.cfg["lens"]["init"] != "data":
            return
        from dofnerf.dof.estimate import estimate_lenses, summarise

        scene = self.datamodule.scene
        lens_cfg = self.cfg["lens"]
        gamma = float(self.cfg["method"]["gamma"])
        P = min(int(self.cfg["train"]["patch_size"]), scene.height, scene.width)
        evidence = self.lens_evidence(scene, P, int(lens_cfg.get("init_patches", 4)))
        groups = {i: int(self.lens.group_of_image[i]) for i in evidence}
        estimates = estimate_lenses(
            evidence, groups, gamma=gamma, patch_size=P,
            in_focus_max_radius_px=float(lens_cfg.get("init_in_focus_max_radius_px", 0.0)),
            in_focus_tolerance=float(lens_cfg.get("init_in_focus_tolerance", 0.0)),
            refine=bool(lens_cfg.get("init_refine", False)),
        )
        ids = sorted(estimates)
        index_t = torch.tensor(ids, device=self.lens.raw_K.device)
        self.lens.set_values(
            index_t,
            K=torch.tensor([estimates[i].K for i in ids], device=index_t.device),
            focus_disparity=torch.tensor([estimates[i].focus_disparity for i in ids], device=index_t.device),
            # Table 6's "fixed" rows: a frozen parameter is fixed at this estimate (lens.fixed_at=estimate)
            frozen_too=str(lens_cfg.get("fixed_at", "estimate")) == "estimate",
        )
        self.lens_init_report = {
            int(i): {"K": e.K, "focus_disparity": e.focus_disparity, "group": e.group, "mse": e.mse,
                     "mse_sharp": e.mse_sharp, "best_blur_max_radius_px": e.max_radius_px, "in_focus": e.in_focus,
                     "group_gain": e.group_gain, "group_radius_px": e.group_radius_px}
            for i, e in estimates.items()
        }
        print(f"lens init: {len(ids)} training images searched; {summarise(estimates)} (working units)", flush=True)

    @torch.no_grad()
    def lens_evidence(self, scene, patch_size: int, patches: int) -> dict:
        """Training image index -> :class:`~dofnerf.dof.estimate.ImageEvidence`: ``patches`` patches of
        ``patch_size`` px on a grid over each training image, rendered by the backbone (evaluation mode),
        with their disparity in the lens model's units and the observed patches."""
        from dofnerf.data.rays import image_rays
        from dofnerf.dof.estimate import ImageEvidence

        units = self.cfg["method"]["units"]
        chunk = int(self.cfg.get("eval", {}).get("chunk_rays", 8192))
        P = patch_size
        anchors = _probe_anchors(scene.height, scene.width, P, count=patches)
        sel = torch.cat(
            [(torch.arange(y, y + P)[:, None] * scene.width + torch.arange(x, x + P)[None, :]).flatten() for y, x in anchors]
        )
        M = len(anchors)
        was_training = self.backbone.training
        self.backbone.eval()
        evidence = {}
        for index in scene.train_ids.tolist():
            rays = image_rays(scene, index)
            out = self.backbone.render_rays_chunked(rays[sel].to(self.device), chunk=chunk)
            disparity = lens_disparity(out.disparity.float().cpu(), units=units, ndc_near=self.scene_info.ndc_near)
            evidence[int(index)] = ImageEvidence(
                sharp=out.rgb.reshape(M, P, P, 3).float().cpu(),
                disparity=disparity.reshape(M, P, P),
                observed=torch.stack([scene.images[index, y : y + P, x : x + P] for y, x in anchors]).float(),
            )
        self.backbone.train(was_training)
        return evidence

    @torch.no_grad()
    def _initialise_lens_from_truth(self) -> None:
        """lens.init=truth (an oracle for scenes with ground truth, e.g. the built-in ones): every
        training image's true K and focus, in working units; frozen parameters are fixed at them too."""
        scene = self.datamodule.scene
        if scene.lens_truth is None or self.cfg["method"]["units"] != "physical":
            raise DofnerfError("lens.init=truth needs a scene with ground-truth lenses (lens_truth.json) and "
                               "method.units=physical")
        ids, K, focus = [], [], []
        for index in scene.train_ids.tolist():
            truth = scene.lens_truth[index]
            ids.append(index)
            K.append(float(truth.K_px_per_disparity or 0.0) * float(scene.scale))
            # an all-in-focus capture has no focus: any value does with K = 0
            focus.append(float(truth.focus_disparity) / float(scene.scale) if truth.focus_disparity else 0.5)
        index_t = torch.tensor(ids, device=self.lens.raw_K.device)
        self.lens.set_values(index_t, K=torch.tensor(K, device=index_t.device),
                             focus_disparity=torch.tensor(focus, device=index_t.device), frozen_too=True)
        print(f"lens init: ground truth of {len(ids)} training images (lens.init=truth)", flush=True)

    # checkpoint extras ----------------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["dofnerf"] = {
            "timings": self.timings,
            "scatter_ran": self.scatter_ran,
            "scatter_skipped": self.scatter_skipped,
            "in_focus_ray_steps": self.in_focus_ray_steps,
            "lens_init_report": self.lens_init_report,
            **(self.identity or {}),
        }

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        extra = checkpoint.get("dofnerf") or {}
        self.timings = {k: list(v) for k, v in (extra.get("timings") or {}).items()}
        self.scatter_ran = int(extra.get("scatter_ran", 0))
        self.scatter_skipped = int(extra.get("scatter_skipped", 0))
        self.in_focus_ray_steps = int(extra.get("in_focus_ray_steps", 0))
        self.lens_init_report = extra.get("lens_init_report")


def initial_lens_values(lens_cfg: dict, units: str, ndc_near: float) -> tuple[float, float]:
    """(K, focus disparity) the lens starts from: ``lens.init_K`` / ``lens.init_focus_disparity``, where
    null the released trainer's constant in the method's units (:func:`~dofnerf.dof.lens.released_constant_lens`).
    ``lens.fixed_at=released`` makes a frozen parameter keep that constant (the data-driven estimate then
    sets the learnable ones only)."""
    from dofnerf.dof.lens import released_constant_lens

    released_K, released_focus = released_constant_lens(units, ndc_near)
    K = lens_cfg.get("init_K")
    focus = lens_cfg.get("init_focus_disparity")
    if str(lens_cfg.get("fixed_at", "estimate")) == "released":
        K = released_K if not lens_cfg.get("learn_aperture", True) else K
        focus = released_focus if not lens_cfg.get("learn_focus", True) else focus
    return (released_K if K is None else float(K)), (released_focus if focus is None else float(focus))


def _probe_anchors(height: int, width: int, patch: int, count: int) -> list[tuple[int, int]]:
    """About ``count`` patch corners on a rows x cols grid spread evenly over the image, rows / cols
    following the image's aspect ratio (12 patches of 32 px tile a 128 x 96 image exactly); clamped
    inside the image, duplicates removed, row-major."""
    count = max(1, int(count))
    rows = max(1, min(count, int(round(math.sqrt(count * height / width)))))
    cols = max(1, int(math.ceil(count / rows)))
    ys = torch.linspace(0, height - patch, rows).round().long().tolist()
    xs = torch.linspace(0, width - patch, cols).round().long().tolist()
    return list(dict.fromkeys((y, x) for y in ys for x in xs))


def _as_node(container: Any):
    from omegaconf import OmegaConf

    return OmegaConf.create(container) if isinstance(container, dict) else container

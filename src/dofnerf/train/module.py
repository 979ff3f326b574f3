"""The LightningModule: a backbone, and for DoF-NeRF the DoF plug-in (lens parameters + scatter head).

Training uses manual optimisation so that one step can be timed in parts (field / scatter / optimiser)
and so that the batch, the learning rate and the random seed of every step are pure functions of the
global step (:mod:`.step_plan`, :mod:`.optim`): a run resumed from a checkpoint continues exactly where
it stopped, in the right phase. The pieces live beside it: the optimiser (:mod:`.optim`), the step plan
(:mod:`.step_plan`), the watchdog (:mod:`.watchdog`), timings and the scatter cost probe
(:mod:`.timing`), the lens search (:mod:`.lens_search`) and parameter averages (:mod:`.ema`).
"""

from __future__ import annotations

import time
from contextlib import contextmanager
from typing import Any, Iterator, Optional

import lightning as L
import torch
import torch.nn.functional as F
from omegaconf import OmegaConf
from torch import Tensor

from dofnerf.api import Backbone, RenderOutput, SceneInfo
from dofnerf.config import ModuleConfig, instantiate
from dofnerf.dof.head import ScatterHead
from dofnerf.dof.lens import LensParams
from dofnerf.dof.schedule import JOINT, phase_at
from dofnerf.dof.units import k_factor_for_units
from dofnerf.errors import DofnerfError
from dofnerf.ops.scatter import backend_setting
from dofnerf.runs.scores import psnr_from_mse
from dofnerf.train.ema import ParameterEMA
from dofnerf.train.lens_search import initial_lens_values, max_radius_px, search_lens
from dofnerf.train.optim import build_optimizer, set_learning_rates
from dofnerf.train.step_plan import JOINT_RAYS, in_focus_images, plan_step, seed_step_rng, step_seed
from dofnerf.train.timing import probe_repeats, probe_scatter_cost, probe_steps, sync
from dofnerf.train.watchdog import check_step


class DofNerfModule(L.LightningModule):
    """Train a backbone, optionally with the DoF plug-in.

    Args:
        cfg: what the module reads of the run's config, one typed object
            (:func:`dofnerf.config.schema.module_config` of a composed or saved config).
        scene_info: passed to the backbone's constructor.
        num_images: number of images (lens parameters are per image).
        identity: the run's ``{"config_hash", "config"}``, saved in checkpoints.
        lens_group_of_image: (num_images,) lens group of every image (images of a group share K; see
            :mod:`dofnerf.dof.estimate`); None: one group per image.
        lens_focus_set_of_image: (num_images,) focus set of every image (images of a set share one focus
            disparity); None: one focus per image.
    """

    def __init__(self, cfg: ModuleConfig, scene_info: SceneInfo, num_images: int, *,
                 identity: Optional[dict] = None, lens_group_of_image: Optional[list[int]] = None,
                 lens_focus_set_of_image: Optional[list[int]] = None) -> None:
        super().__init__()
        self.cfg = cfg
        # {"config_hash", "config"} of the run (runs/folder.py): saved in every checkpoint, so that a
        # resume can tell a checkpoint of another configuration
        self.identity = identity
        self.scene_info = scene_info
        self.backbone: Backbone = instantiate(OmegaConf.create(cfg.backbone), "backbone", scene_info=scene_info)
        if not isinstance(self.backbone, Backbone):
            raise DofnerfError(f"backbone {cfg.backbone.get('_target_')} is not a dofnerf.api.Backbone subclass")
        method = cfg.method
        self.use_dof = bool(method.dof)
        self.lens: Optional[LensParams] = None
        self.head: Optional[ScatterHead] = None
        if self.use_dof:
            lens = cfg.lens
            init_K, init_focus = initial_lens_values(lens, method.units, scene_info.ndc_near)
            self.lens = LensParams(
                num_images,
                init_K=init_K,
                init_focus_disparity=init_focus,
                learn_aperture=bool(lens.learn_aperture),
                learn_focus=bool(lens.learn_focus),
                k_factor=k_factor_for_units(method.units),
                aperture_param=str(lens.aperture_param),
                group_of_image=lens_group_of_image,
                focus_param=str(lens.focus_param),
                focus_set_of_image=lens_focus_set_of_image,
            )
            backend_setting()  # a bad DOFNERF_SCATTER fails here, not at the first scatter
            self.head = ScatterHead(
                gamma=float(method.gamma),
                units=method.units,
                scatter_coarse=bool(method.scatter_coarse),
                in_focus_radius_px=float(method.in_focus_radius_px),
                ndc_near=scene_info.ndc_near,
                depth_gradient=bool(method.depth_gradient),
            )
        # persisted so that a resumed run does not redo the data-driven lens initialisation
        self.register_buffer("lens_initialised", torch.tensor(False))
        # train.ema_decay: averages of the backbone's parameters that every evaluation reads (train/ema.py)
        ema_decay = cfg.train.ema_decay
        self.parameter_ema: Optional[ParameterEMA] = (
            ParameterEMA(self._averaged_parameters(), float(ema_decay)) if ema_decay is not None else None
        )
        self.automatic_optimization = False
        self.timings: dict[str, list[float]] = {}
        self.scatter_skipped = 0
        self.scatter_ran = 0
        self.in_focus_ray_steps = 0
        self.lens_init_report: Optional[dict] = None
        # seconds of the lens initialisation (training work) and of the scatter cost probe (measurement:
        # the curve callback leaves it out of the training time); saved in checkpoints
        self.lens_search_seconds: Optional[float] = None
        self.probe_seconds = 0.0
        # seconds this launch waited for its turn in an interleaved benchmark (train/interleave.py): not
        # training time either, and not saved (a resumed launch waits anew)
        self.paused_seconds = 0.0
        self._probe_inputs = None
        self._probe_at = probe_steps(cfg.train.steps, cfg.train.pretrain_steps)
        self._probe_repeats = probe_repeats(cfg.train.steps, cfg.train.pretrain_steps)

    # ------------------------------------------------------------------------------------------------
    # optimiser: one param group per named group of the backbone, plus "lens" (train/optim.py)
    def configure_optimizers(self):
        lens_lr = self.cfg.lens.lr if self.lens is not None else 0.0
        lens_optimizer = str(self.cfg.lens.optimizer) if self.lens is not None else "adam"
        return build_optimizer(self.backbone, self.lens, self.cfg.train, lens_lr, lens_optimizer=lens_optimizer)

    def _optimizer_list(self) -> list:
        """The step's optimisers (Lightning's wrappers): one, or the field's and the lens's."""
        optimizers = self.optimizers()
        return list(optimizers) if isinstance(optimizers, (list, tuple)) else [optimizers]

    # ------------------------------------------------------------------------------------------------
    @property
    def datamodule(self):
        return self.trainer.datamodule

    def phase(self, step: Optional[int] = None) -> str:
        step = self.global_step if step is None else step
        return phase_at(step, int(self.cfg.train.pretrain_steps), dof=self.use_dof)

    def _record(self, name: str, value: float) -> None:
        self.timings.setdefault(name, []).append(value)

    def training_step(self, batch: Any, batch_idx: int) -> Tensor:
        step = int(self.global_step)
        seed_step_rng(step_seed(self.cfg.seed, step), self.device)
        optimizers = self._optimizer_list()
        raw_optimizers = [o.optimizer if hasattr(o, "optimizer") else o for o in optimizers]
        phase = self.phase(step)
        if phase == JOINT and not bool(self.lens_initialised):
            self.initialise_lens()
        if self.backbone.on_train_step(step) and self.parameter_ema is not None:
            # the backbone rewrote its parameters (an upsampling): the averages restart from them
            self.parameter_ema.reset(self._averaged_tensors())
        device = self.device

        sync(device)
        t0 = time.perf_counter()
        loss, parts, psnr_value, label = self._loss(step, phase, device)
        sync(device)
        t2 = time.perf_counter()
        # the field rate depends on the step's batch: a joint patch step takes train.joint_lr (ramped up)
        lrs = set_learning_rates(raw_optimizers, step, self.cfg.train, dof=self.use_dof, patch_step=label == JOINT)
        for optimizer in optimizers:
            optimizer.zero_grad(set_to_none=True)
        self.manual_backward(loss)
        sync(device)
        t3 = time.perf_counter()
        if self.cfg.watchdog.enabled:
            check_step(self, step, loss, parts)
        clip = self.cfg.train.grad_clip
        if clip:
            torch.nn.utils.clip_grad_norm_(self.parameters(), float(clip))
        optimizers[0].step()
        for raw in raw_optimizers[1:]:
            # the lens optimiser steps unwrapped: Lightning counts every wrapped optimiser step as a global
            # step, and the schedule is a function of the global step (one per training step)
            raw.step()
        if self.parameter_ema is not None:
            self.parameter_ema.update(self._averaged_tensors())
        sync(device)
        t4 = time.perf_counter()
        self._record(f"{label}_forward_ms", (t2 - t0) * 1e3)
        self._record(f"{label}_backward_ms", (t3 - t2) * 1e3)
        self._record(f"{label}_optimizer_ms", (t4 - t3) * 1e3)
        self._record(f"{label}_step_ms", (t4 - t0) * 1e3)
        if self._probe_inputs is not None:
            if step in self._probe_at:
                # at a few joint steps, time the same step with and without the scatter (a ratio in one run)
                probe_started = time.perf_counter()
                with_ms, without_ms = probe_scatter_cost(self, *self._probe_inputs, self.scatter_patch,
                                                         self._probe_repeats)
                self.probe_seconds += time.perf_counter() - probe_started
                self._record("probe_with_scatter_ms", with_ms)
                self._record("probe_without_scatter_ms", without_ms)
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
        plan = plan_step(step, phase, self.datamodule, pretrain_steps=int(self.cfg.train.pretrain_steps),
                         in_focus_patch_every=int(self.cfg.method.in_focus_patch_every) if self.use_dof else 0,
                         in_focus_for=self.in_focus_images_for_rays)
        batch, label = plan.batch, plan.label
        lens_part = None
        if label != JOINT:
            if label == JOINT_RAYS:
                self.in_focus_ray_steps += 1
            rays = batch["rays"].to(device)
            target = batch["rgb"].to(device)
            t0 = time.perf_counter()
            out = self.backbone(rays, training=True)
            sync(device)
            self._record(f"{label}_field_forward_ms", (time.perf_counter() - t0) * 1e3)
            predictions = out.supervised_rgbs()
            lens_part = self._lens_only_patch_loss(plan.lens_patch, device) if plan.lens_patch is not None else None
        else:
            rays = batch["rays"].to(device)
            target = batch["rgb"].to(device)  # (P, P, 3)
            P_h, P_w = target.shape[0], target.shape[1]
            t0 = time.perf_counter()
            out = self.backbone(rays, training=True)
            sync(device)
            t1 = time.perf_counter()
            predictions, ran = self.scatter_patch(out, int(batch["image_index"]), P_h, P_w)
            sync(device)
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
            psnr_value = psnr_from_mse(float(parts["rgb"].detach()))
        return loss, parts, psnr_value, label

    def in_focus_images_for_rays(self, image_index: int) -> Optional[Tensor]:
        """The (K,) in-focus training images whose random rays replace a joint step's patch of
        ``image_index``, or None when that image is not in focus (the step uses its patch).

        An image is in focus when its largest possible radius, K_i max |d - d_F,i| over the scene's
        disparity range, is below ``method.in_focus_radius_px``; off with
        ``method.in_focus_images_as_rays=false``.
        """
        method = self.cfg.method
        if self.lens is None or not bool(method.in_focus_images_as_rays):
            return None
        train_ids = self.datamodule.scene.train_ids.to(torch.int64)  # CPU, as max_radius_px and the samplers
        return in_focus_images(train_ids, self.max_radius_px(), image_index, float(method.in_focus_radius_px))

    def _lens_only_patch_loss(self, batch: dict, device: torch.device) -> Tensor:
        """MSE of an in-focus image's scattered patch with the field detached: a gradient for that
        image's K and focus only (through the head's in-focus path), none for the field."""
        rays = batch["rays"].to(device)
        target = batch["rgb"].to(device)
        with torch.no_grad():
            out = self.backbone(rays, training=True)
        predictions, _ = self.scatter_patch(out, int(batch["image_index"]), target.shape[0], target.shape[1])
        return sum(F.mse_loss(pred, target) for pred in predictions.values())

    def max_radius_px(self) -> Tensor:
        """(N,) largest |defocus radius| (pixels) each image's lens can give over the scene's disparity
        range (:func:`dofnerf.train.lens_search.max_radius_px`)."""
        assert self.lens is not None and self.head is not None
        return max_radius_px(self.lens, self.head.units, self.scene_info)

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

    def initialise_lens(self) -> None:
        """Start of the joint phase: K per lens group and focus per image estimated from the pretrained
        field (lens.init=data), the true lenses (lens.init=truth), else the constants
        (:mod:`dofnerf.train.lens_search`). Runs once; the flag is saved in checkpoints."""
        assert self.lens is not None
        self.lens_initialised.fill_(True)
        started = time.perf_counter()
        report = search_lens(self)
        self.lens_search_seconds = time.perf_counter() - started
        if report is not None:
            self.lens_init_report = report

    # checkpoint extras ----------------------------------------------------------------------------
    def on_save_checkpoint(self, checkpoint: dict) -> None:
        checkpoint["dofnerf"] = {
            "timings": self.timings,
            "scatter_ran": self.scatter_ran,
            "scatter_skipped": self.scatter_skipped,
            "in_focus_ray_steps": self.in_focus_ray_steps,
            "lens_init_report": self.lens_init_report,
            "lens_search_seconds": self.lens_search_seconds,
            "probe_seconds": self.probe_seconds,
            **(self.identity or {}),
        }

    def on_load_checkpoint(self, checkpoint: dict) -> None:
        extra = checkpoint.get("dofnerf") or {}
        self.timings = {k: list(v) for k, v in (extra.get("timings") or {}).items()}
        self.scatter_ran = int(extra.get("scatter_ran", 0))
        self.scatter_skipped = int(extra.get("scatter_skipped", 0))
        self.in_focus_ray_steps = int(extra.get("in_focus_ray_steps", 0))
        self.lens_init_report = extra.get("lens_init_report")
        self.lens_search_seconds = extra.get("lens_search_seconds")
        self.probe_seconds = float(extra.get("probe_seconds") or 0.0)

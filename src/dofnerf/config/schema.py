"""The typed config schemas: one dataclass per config group, registered in Hydra's ConfigStore.

Every key of the training config has its type and its default here, and nowhere else: the YAML files
under ``conf/`` extend these schemas (``defaults: [base_<group>, _self_]``) and set only what differs
(a profile's step counts, a data option's layout). A value of the wrong type (``train.lr=abc``) fails
at composition, naming the key. The string under each field is its documentation: ``dofnerf-train
--help`` lists every key with it (:mod:`dofnerf.config.help`).

Keys are exactly those the YAML always had, so a run's config hash (:mod:`dofnerf.config.identity`) is
what it was before the schemas existed.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Dict, List, Optional

from omegaconf import MISSING, DictConfig, OmegaConf


# ---------------------------------------------------------------------------------------------------
# data


@dataclass
class DataConfig:
    """The ``data`` group: which scene, where it is, how it is split (every data option)."""

    kind: str = MISSING
    """builtin (a generated benchmark scene) | folder (``<root>/<scene>``) | path (``root`` is the scene folder)"""
    scene: str = MISSING
    """scene name: a built-in scene (``dofnerf-scene list=true``), the folder under ``root``, or a name for run folders"""
    root: Optional[str] = None
    """folder that holds the scenes (kind folder), or the scene folder itself (kind path); unused for built-in scenes"""
    layout: str = "triplet"
    """triplet (``images_<factor>/{f11,f4_obj,f4_bak}``) | llff (one ``images_<factor>/`` folder)"""
    factor: Any = 1
    """image downsampling factor: reads ``images_<factor>/``; ``auto`` (data=path): the smallest integer
    factor whose decoded images fit ``max_image_memory_mb``"""
    holdout: int = 8
    """every holdout-th image (index % holdout == 0) is a test view"""
    train_mix: str = "alternate"
    """training images: alternate (f4_bak odd / f4_obj even) | f4_obj | f4_bak | f11"""
    ndc: bool = True
    """rays in normalised device coordinates (forward-facing scenes)"""
    sparse_points: Optional[str] = "none"
    """DS-NeRF sparse depth: none (or null) | colmap (``sparse_points.npz`` from dofnerf-colmap) | groundtruth (from ``depth/``)"""


@dataclass
class PathDataConfig(DataConfig):
    """``data=path``: one scene folder given directly (e.g. dofnerf-colmap's output), with the options of
    users' photos: the image memory budget and what the held-out views are scored against."""

    max_image_memory_mb: float = 2048.0
    """factor=auto: memory budget (MiB) of the decoded float32 images (every image set the loader holds)"""
    photos_sharp: bool = True
    """whether the held-out photos are sharp references (false for shallow-DoF photos: metrics.json then
    says so and adds a refocused score)"""
    aif_folder: Optional[str] = None
    """a folder (relative to root, or absolute) of all-in-focus photos, one per pose (llff layout)"""
    sharp_every: Optional[int] = None
    """k: every k-th photo (index % k == 0) is sharp and held out (Deblur-NeRF's split; sets holdout)"""


@dataclass
class BuiltinDataConfig(DataConfig):
    """``data=builtin``: a generated benchmark scene (written into the cache on first use)."""

    kind: str = "builtin"
    scene: str = "cards"
    """a built-in scene: cards | floor | deep | highlights | flat | hard, or proc-<seed> (a procedural
    scene of the generalisation suite, seed >= 0; ``dofnerf-scene list=true``)"""
    width: int = 128
    """image width in pixels"""
    height: int = 96
    """image height in pixels"""
    num_views: int = 24
    """number of camera views"""
    scene_seed: int = 0
    """seed of the scene generator (camera jitter, textures)"""


# ---------------------------------------------------------------------------------------------------
# method and lens


@dataclass
class MethodConfig:
    """The ``method`` group: the backbone alone (nerf) or with the DoF plug-in (dof)."""

    name: str = MISSING
    """the method's name in run folders and reports: nerf | dof | dof_paper"""
    dof: bool = MISSING
    """whether the DoF plug-in (scatter head + per-image lens parameters) trains with the backbone"""


@dataclass
class NerfMethodConfig(MethodConfig):
    """``method=nerf``: the backbone alone, trained on random rays for all steps (no scatter, no lens)."""

    name: str = "nerf"
    dof: bool = False


@dataclass
class DofMethodConfig(MethodConfig):
    """``method=dof``: concentrate (the backbone) then scatter (Algorithm 1) with per-image lens parameters."""

    name: str = "dof"
    dof: bool = True
    gamma: float = 2.0
    """gamma of Algorithm 1's scatter (released trainer: 2; render helpers and BokehMe: 4)"""
    units: str = "physical"
    """physical: metric inverse depth | legacy: the released trainer's (1/t_ndc)/5 disparity and K x 10"""
    scatter_coarse: bool = True
    """also scatter the coarse output (with the fine disparity), as the authors do"""
    in_focus_radius_px: float = 0.05
    """skip the scatter for a patch whose largest |defocus radius| is below this (pixels)"""
    depth_gradient: bool = True
    """the blur's gradient reaches the field through the rendered disparity that sets each pixel's radius
    (Algorithm 1 as a differentiable function of the concentrated depth); false: the disparity is taken
    as a constant in the scatter, so the field learns from colour only and the lens from both"""
    in_focus_images_as_rays: bool = True
    """joint phase: a step whose image is in focus (K |d - d_F| < in_focus_radius_px over the whole
    disparity range) trains the field on random rays of the in-focus images instead of the patch
    (false: always the patch, as the paper)"""
    in_focus_patch_every: int = 8
    """with in_focus_images_as_rays: every in_focus_patch_every-th joint step the patch also gives that
    image's lens (only, field detached) a gradient, so it can leave focus (0: never)"""


@dataclass
class LensConfig:
    """The ``lens`` group: which lens parameters learn (Table 6 rows), how they start, their positivity,
    grouping and optimiser."""

    learn_aperture: bool = True
    """the aperture K learns (false: frozen, at ``fixed_at``)"""
    learn_focus: bool = True
    """the focus disparity of every image learns (false: frozen, at ``fixed_at``)"""
    init: str = "data"
    """data: grid search on the pretrained field at the start of the joint phase | constant: init_K and
    init_focus_disparity | truth: the scene's ground-truth lenses (an oracle, built-in scenes)"""
    groups: str = "auto"
    """images that share one K: aperture (f4_obj + f4_bak, f11 apart) | image (one K per image, the paper)
    | all | auto (aperture when the layout says it, else image)"""
    focus_groups: str = "image"
    """images that share one focus disparity: setting (the images of one focus setting: all f4_obj, all
    f4_bak) | image (one focus per image, the paper) | auto (setting when the layout says it, else image)"""
    init_in_focus_tolerance: float = 0.0
    """data init: K = 0 when the group's best blur improves its relative MSE by less than this; 0 = off
    (the defaults were chosen on the tuning seeds: docs/method.md)"""
    init_in_focus_max_radius_px: float = 0.5
    """data init: K = 0 when the group's median largest radius at its best blur is below this (pixels); 0 = off"""
    init_refine: bool = True
    """data init: a second pass around the first pass's best: a finer K ladder, then a finer focus ladder"""
    init_search: str = "climb"
    """data init: climb (every image; the K ladder is climbed from 0 and the climb stops two worse rungs
    past the best) | full (every image scores every K rung) | fast (the climb on 6 images per group; the
    others get their focus at the group's K)"""
    init_field_blur: str = "none"
    """data init: none (candidates scatter the pretrained field as if sharp) | mean (the field is taken as
    blurred by the mean squared radius of all training images at each pixel, so a candidate adds only
    the rest: dof/estimate.py)"""
    init_known_sharp: bool = True
    """data init: training images the data declares all-in-focus (the f11 capture of a triplet or
    built-in scene; llff photos with data.photos_sharp=true) start in focus (K = 0, still learnable)
    without a search (train/lens_search.py); false: the search decides for them too"""
    init_K_scale: float = 1.0
    """data init: the learned K starts at this multiple of the estimate (a field pretrained on captures of
    different focus averages them, so the estimate is low)"""
    init_patches: int = 12
    """data init: patches per image (train.patch_size)"""
    init_placement: str = "depth"
    """data init: where the patches go: depth (per image, where a coarse render's disparity varies most:
    train/lens_search.py; chosen on the tuning seeds, docs/method.md) | grid (the same grid over every
    image, the former default)"""
    init_K: Optional[float] = None
    """constant initial K (method.units); null: the released trainer's (raw 0.5, x10 in legacy units: K = 5;
    in physical units the K that blurs like it near its focus, dof/lens.py)"""
    init_focus_disparity: Optional[float] = None
    """constant initial focus disparity; null: the released trainer's (0.5 legacy, 0.6 / ndc_near physical)"""
    fixed_at: str = "estimate"
    """a frozen parameter (Table 6 rows aperture_only / focus_only) is fixed at: estimate (the data-driven
    estimate at the joint phase's start) | released (the released trainer's constant)"""
    focus_param: str = "softplus"
    """focus positivity: softplus | relu (the released code's relu(x) + 1e-5)"""
    lr: float = 1.0e-2
    """the lens parameters' own (constant) learning rate"""
    optimizer: str = "lazy_adam"
    """lazy_adam: an image's lens entries move only on the steps that draw it (dof/lazy_adam.py) | adam:
    plain Adam (the released trainer)"""
    aperture_param: str = "log"
    """log: K = e^raw (steps relative to K, any scene scale) | softplus: K = log(1 + e^raw) | relu (the
    released code's relu(x) + 1e-5)"""


@dataclass
class SearchConfig:
    """``search``: hyper-parameter search over several scenes (runs/objective.py)."""

    scenes: Optional[List[str]] = None
    """data.scene values to train this configuration on, one after another; the app then returns their
    mean all-in-focus PSNR (what an Optuna sweep maximises); null: the one data.scene"""


# ---------------------------------------------------------------------------------------------------
# training, evaluation, checkpoints


@dataclass
class TrainConfig:
    """``train``: the optimisation schedule (a profile sets the step counts)."""

    steps: int = MISSING
    """total optimisation steps (both phases); set by the profile"""
    pretrain_steps: int = MISSING
    """phase 1 (random rays, no scatter); the joint phase runs from here to ``steps``"""
    batch_rays: int = 1024
    """rays per phase-1 step"""
    patch_size: int = 48
    """N_patch: phase-2 patch side in pixels (one patch of one image per step)"""
    anchor_stride: int = 16
    """N_anchor: distance between patch anchors in pixels"""
    anchor_mode: str = "topleft"
    """topleft (the released code) | center (the paper's wording)"""
    lr: float = 5.0e-4
    """field learning rate (NeRF: 5e-4)"""
    joint_lr: Optional[float] = 2.0e-4
    """field learning rate of the joint phase's patch steps (released trainer: 2e-4); null = keep lr
    (a joint step on random rays of in-focus images always keeps lr)"""
    joint_warmup_steps: int = 0
    """a patch step's field rate ramps linearly from 0 to its scheduled value over the first this-many
    joint steps (Adam's moments, fitted to random-ray gradients, meet one-patch gradients at the switch:
    docs/method.md); 0 = off"""
    lr_decay_steps: int = 250000
    """steps over which the learning rate falls by lr_decay_factor"""
    lr_decay_factor: float = 0.1
    """lr * factor ** (step / lr_decay_steps); the step counter is not reset at the phase switch"""
    grad_clip: Optional[float] = None
    """clip the gradient norm of all parameters to this; null = off"""
    precision: str = "32-true"
    """Lightning's precision argument"""
    sparse_batch_rays: int = 512
    """depth-supervised backbones (DS-NeRF): sparse-depth rays per step"""
    adam_betas: Optional[List[float]] = None
    """Adam (beta1, beta2) of the backbone's groups; null = the backbone's adam_defaults() or (0.9, 0.999)"""
    adam_eps: Optional[float] = None
    """Adam eps of the backbone's groups; null = the backbone's adam_defaults() or 1e-8"""
    ema_decay: Optional[float] = None
    """evaluate an exponential moving average of the backbone's parameters with this decay; null = off"""
    group_lr: Dict[str, float] = field(default_factory=dict)
    """per parameter-group learning rates, e.g. +train.group_lr.decoder=1e-3 (default: the backbone's default_lrs(), else lr)"""
    stop_at_step: Optional[int] = None
    """stop (with a checkpoint) after this step; rerun the same command to resume"""


@dataclass
class EvalConfig:
    """``eval``: the all-in-focus test-view scores and the speed-vs-error curve."""

    lpips_net: str = "alex"
    """alex | vgg; LPIPS is null (with a notice) when the ImageNet weights are not cached"""
    chunk_rays: int = 8192
    """rays rendered per chunk at evaluation"""
    curve_every: int = 250
    """steps between speed-vs-error points (PSNR on ``curve_views`` test views) and previews"""
    curve_views: int = 1
    """test views scored at each curve point (0: no curve)"""
    preview_every: int = "${.curve_every}"  # type: ignore[assignment]  # an interpolation: curve_every
    """steps between preview images (previews are written at every curve point)"""


@dataclass
class CheckpointConfig:
    """``checkpoint``: how often the resumable checkpoint is written."""

    every_steps: int = 500
    """steps between checkpoints (atomic; a kill loses at most this many steps)"""


@dataclass
class WatchdogConfig:
    """``watchdog``: stop on the first non-finite loss or gradient."""

    enabled: bool = True
    """raise (with a debug checkpoint) on the first NaN or infinity in the loss or a gradient"""


@dataclass
class TrainerConfig:
    """``trainer``: arguments of ``lightning.Trainer`` (max_steps, callbacks and loggers are the framework's)."""

    accelerator: str = "auto"
    """cpu | gpu | auto"""
    devices: Any = 1
    """Lightning's devices argument (a count, a list of indices or auto)"""
    deterministic: Any = False
    """Lightning's deterministic argument (true | false | warn)"""
    log_every_n_steps: int = 25
    """steps between log rows (CSV and TensorBoard)"""
    enable_progress_bar: bool = True
    """a progress bar on a terminal, plain progress lines otherwise; false: neither"""


# ---------------------------------------------------------------------------------------------------
# the root of dofnerf-train


@dataclass
class LoggerConfig:
    """The ``logger`` group: where training logs go (csv | tensorboard | wandb)."""

    csv: bool = True
    """CSV metrics (<run>/logs/csv-N/metrics.csv)"""
    tensorboard: bool = True
    """TensorBoard (<run>/logs/tb)"""
    wandb: bool = False
    """Weights & Biases (needs the wandb package)"""
    preview_images: bool = True
    """TensorBoard / W&B: the preview strip at every curve point"""
    wandb_project: str = "dofnerf"
    """W&B project name"""


@dataclass
class RunConfig:
    """The root of ``dofnerf-train``'s config (``conf/train.yaml`` extends it)."""

    data: Any = MISSING
    """the scene (group ``data``: builtin | triplet | llff | path; schema DataConfig / BuiltinDataConfig)"""
    backbone: Any = MISSING
    """the backbone's constructor arguments (group ``backbone``; each built-in backbone has its schema)"""
    method: Any = MISSING
    """nerf | dof (group ``method``; schema NerfMethodConfig / DofMethodConfig)"""
    lens: LensConfig = field(default_factory=LensConfig)
    search: SearchConfig = field(default_factory=SearchConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    watchdog: WatchdogConfig = field(default_factory=WatchdogConfig)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    """the ``logger`` group: csv | tensorboard (CSV + TensorBoard, the default) | wandb; not part of a run's identity"""
    seed: int = 0
    """seed of the model initialisation, the samplers and every step's random draws"""
    output_root: str = "runs"
    """where runs go"""
    run_name: str = MISSING
    """the run folder's name under output_root (the template in conf/train.yaml says what it holds)"""
    resume: Any = True
    """true: continue from <run_dir>/checkpoints/last.ckpt when its config hash matches; false: train from
    scratch; or the path of a checkpoint of the same configuration"""
    force: bool = False
    """train from scratch in the run folder: overwrites a finished run, a checkpoint or another configuration"""
    reuse_from: Optional[str] = None
    """a folder of finished runs: a run whose config hash equals one of them is copied from it instead of trained"""
    threads: Optional[int] = None
    """torch threads (CPU); null = min(cpu count, 8); two processes training at once on 2 cores halve both"""
    report: Any = None
    """set by sweep configs: which table a sweep is and the paper scenes (read by dofnerf-report)"""
    backbone_profile: Any = MISSING
    """not a setting: unset, except ``{}`` where a backbone_profile file only includes another one
    (``<backbone>_bench`` includes ``<backbone>_cpu``); kept so that those runs keep their config hash"""


# ---------------------------------------------------------------------------------------------------
# what the LightningModule reads


@dataclass
class ModuleConfig:
    """The part of a run's config that the LightningModule reads, as one typed object (built by
    :func:`module_config` from a composed config or from a saved run's)."""

    backbone: Dict[str, Any]
    """the backbone's constructor arguments with ``_target_`` (resolved)"""
    method: MethodConfig
    lens: LensConfig
    train: TrainConfig
    eval: EvalConfig
    watchdog: WatchdogConfig
    seed: int


def method_schema(method: Any) -> type:
    """The schema of a ``method`` node: :class:`DofMethodConfig` when it trains the DoF plug-in."""
    return DofMethodConfig if bool(method.get("dof")) else NerfMethodConfig


def data_schema(data: Any) -> type:
    """The schema of a ``data`` node: :class:`BuiltinDataConfig` for a built-in scene."""
    kind = data.get("kind")
    return BuiltinDataConfig if kind == "builtin" else PathDataConfig if kind == "path" else DataConfig


def typed(node: Any, schema: type, *, lenient: bool = False) -> Any:
    """``node`` (a config node, resolved against its own root, or a mapping) as a ``schema`` instance:
    the schema's defaults where the node has no value; an OmegaConf ValidationError naming the key for
    a value of the wrong type. ``lenient``: keys the schema does not know are dropped (a saved run
    written by another version) instead of refused."""
    values = OmegaConf.to_container(node, resolve=True) if OmegaConf.is_config(node) else dict(node or {})
    if lenient:
        known = {f.name for f in fields(schema)}
        values = {k: v for k, v in values.items() if k in known}
    return OmegaConf.to_object(OmegaConf.merge(OmegaConf.structured(schema), values))


def module_config(cfg: DictConfig, *, lenient: bool = False) -> ModuleConfig:
    """The :class:`ModuleConfig` of a composed run config (or, ``lenient``, of a saved run's, whose
    missing keys take the schema defaults: see :func:`typed`)."""
    def node(name: str) -> Any:
        return cfg.get(name) if lenient else cfg[name]

    return ModuleConfig(
        backbone=OmegaConf.to_container(cfg.backbone, resolve=True),
        method=typed(node("method"), method_schema(cfg.method), lenient=lenient),
        lens=typed(node("lens"), LensConfig, lenient=lenient),
        train=typed(node("train"), TrainConfig, lenient=lenient),
        eval=typed(node("eval"), EvalConfig, lenient=lenient),
        watchdog=typed(node("watchdog"), WatchdogConfig, lenient=lenient),
        seed=int(cfg.seed),
    )


# ---------------------------------------------------------------------------------------------------
# the other apps


@dataclass
class SavedRunAppConfig:
    """The keys of every app that loads a finished run (``dofnerf-eval``, ``dofnerf-render``)."""

    run_dir: str = MISSING
    """the run folder (written by dofnerf-train)"""
    checkpoint: Optional[str] = None
    """a checkpoint file; null = <run_dir>/checkpoints/last.ckpt"""


@dataclass
class EvalAppConfig(SavedRunAppConfig):
    """``dofnerf-eval``: re-score a finished run's test views (all-in-focus, no scatter)."""

    lpips_net: Optional[str] = None
    """alex | vgg; null = the run's eval.lpips_net"""
    device: str = "auto"
    """cpu | cuda | auto (cuda when available)"""


@dataclass
class RenderAppConfig(SavedRunAppConfig):
    """``dofnerf-render``: controllable depth of field from novel viewpoints (lens values in dataset units)."""

    out: Optional[str] = None
    """output folder; null = <run_dir>/render"""
    path: str = "test"
    """test: the test views | spiral: a spiral around the mean pose | train: the training views | camera_path"""
    camera_path: Optional[str] = None
    """path=camera_path: JSON {"poses": [3x4 or 4x4 camera-to-world]} in poses_bounds.npy's frame (spiral writes one)"""
    video: bool = True
    """spiral / camera_path: also path_aif.<video_format> and path_dof.<video_format>"""
    lens_of: Optional[int] = None
    """a training image index: render with that image's learned lens (K and focus)"""
    focus_at: Any = None
    """x,y: focus each view on its pixel (x, y), read from the rendered depth"""
    depth: str = "none"
    """none | npy (float32, dataset units) | png16 (16-bit, scale in depth_scale.json): raw depth per view"""
    point_cloud: bool = False
    """points.ply: coloured points from the rendered depths, in poses_bounds.npy's frame"""
    point_stride: int = 4
    """point cloud: every point_stride-th pixel in x and y"""
    views: Optional[List[int]] = None
    """indices into the chosen path (null = all test views; for spiral, ``frames`` poses)"""
    frames: int = 30
    """spiral frames, and frames per sweep video"""
    aperture_K: Optional[float] = None
    """K, pixels of CoC radius per unit inverse depth (dataset units); 0 = all in focus; null = the learned mean"""
    focus_distance: Optional[float] = None
    """focus as a distance (dataset units); null = the learned mean"""
    focus_disparity: Optional[float] = None
    """focus as an inverse distance (takes precedence over focus_distance)"""
    blades: Optional[int] = None
    """polygonal bokeh: number of aperture blades (>= 3); null = round"""
    rotation_deg: float = 0.0
    """polygon rotation in degrees"""
    gamma: float = 4.0
    """render-time gamma (BokehMe and the authors' render helpers use 4)"""
    sweeps: List[str] = field(default_factory=lambda: ["focus", "aperture"])
    """videos over the first view: a focus sweep and an aperture sweep"""
    video_format: str = "mp4"
    """mp4 | gif"""
    device: str = "auto"
    """cpu | cuda | auto (cuda when available)"""


@dataclass
class SceneAppConfig:
    """``dofnerf-scene``: write a built-in benchmark scene, list the scenes, or run the synthetic protocol."""

    name: str = "cards"
    """the built-in scene: cards | floor | deep | highlights | flat | hard"""
    out: Optional[str] = None
    """output folder (required unless list=true or synthesize=...)"""
    list: bool = False
    """print the scenes, one line each"""
    width: int = 128
    """image width in pixels"""
    height: int = 96
    """image height in pixels"""
    views: int = 24
    """number of camera views"""
    seed: int = 0
    """seed of the scene generator"""
    lens_samples: Optional[int] = None
    """rays per out-of-focus pixel; null = the scene's default (256; highlights 400, hard 1024)"""
    aa_samples: Optional[int] = None
    """rays per pixel of the all-in-focus images; null = the scene's (64; hard 256)"""
    factor: Optional[int] = None
    """also write images_<factor>/ (box-averaged)"""
    overwrite: bool = False
    """replace the generated files in a non-empty out (other files are kept)"""
    protocol: str = "thinlens"
    """thinlens (exact Monte-Carlo) | synthetic (f4 images from f11 + depth, BokehMe-style)"""
    synthesize: Optional[str] = None
    """a scene folder with images (images/f11/ or images/) and depth/: add f4_bak / f4_obj"""
    blur_parameter: float = 20.0
    """synthetic protocol: CoC radius (pixels) at full normalised disparity"""
    gamma: float = 4.0
    """synthetic protocol: scatter gamma (BokehMe)"""

"""Build a scene from the ``data`` config group (built-in scene or a folder on disk)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from omegaconf import DictConfig, OmegaConf

from dofnerf.config.schema import BuiltinDataConfig, DataConfig, PathDataConfig, data_schema
from dofnerf.data.llff import load_scene, resolve_factor
from dofnerf.data.scene import SceneData
from dofnerf.data.scenes.generate import builtin_scene_path
from dofnerf.data.sparse import DEFAULT_COUNT, attach_sparse_points
from dofnerf.errors import ConfigError, DataError

#: The key of a plain ``data`` mapping (not a config key) that sets how many ground-truth sparse
#: points are sampled (default :data:`dofnerf.data.sparse.DEFAULT_COUNT`).
SPARSE_POINTS_COUNT_KEY = "sparse_points_count"
#: The data=path options' defaults (other kinds have none of these keys).
PATH_DEFAULTS = PathDataConfig()
#: Seed of the ground-truth sparse points of a folder scene (a built-in scene uses its scene_seed).
FOLDER_SPARSE_POINTS_SEED = 0


def data_config(data: Mapping[str, Any]) -> DictConfig:
    """``data`` as a typed config node: a composed node as it is; a plain mapping (or a saved run's
    node) merged onto its schema (:func:`dofnerf.config.schema.data_schema`), whose defaults fill what
    it leaves out. Keys the schema does not know are dropped."""
    if OmegaConf.is_config(data) and OmegaConf.get_type(data) in (DataConfig, BuiltinDataConfig, PathDataConfig):
        return data
    schema = data_schema(data)
    values = OmegaConf.to_container(data, resolve=False) if OmegaConf.is_config(data) else dict(data)
    known = set(OmegaConf.structured(schema).keys())
    return OmegaConf.merge(OmegaConf.structured(schema), {k: v for k, v in values.items() if k in known})


#: What ``data.root`` must point at, per data kind (the end of the "data.root is not set" message).
ROOT_HINTS = {
    "folder": "point it at the folder that holds your scenes (data.root=/path/to/dataset, "
              "or export DOFNERF_DATA=/path/to/dataset)",
    "path": "data=path needs the scene folder, e.g. dofnerf-train data=path data.root=/path/to/scene "
            "(a folder with poses_bounds.npy and images/, as dofnerf-colmap writes)",
}


def _existing_folder(data: DictConfig) -> Path:
    """``data.root`` (joined with ``data.scene`` for data=folder) as an existing folder, or one clear error."""
    root = data.root
    if root in (None, "", "???"):
        raise ConfigError(f"data.root is not set: {ROOT_HINTS[data.kind]}")
    folder = Path(str(root)).expanduser()
    if data.kind == "folder":
        folder = folder / str(data.scene)
        where = f"data.root={root}, data.scene={data.scene}"
    else:
        where = "data.root"
    if not folder.is_dir():
        raise DataError(f"{folder}: scene folder not found ({where})")
    return folder


def scene_folder(data: Mapping[str, Any]) -> Path:
    """The folder of the configured scene; built-in scenes are generated into the cache once."""
    data = data_config(data)
    if data.kind == "builtin":
        return Path(builtin_scene_path(str(data.scene), width=int(data.width), height=int(data.height),
                                       num_views=int(data.num_views), seed=int(data.scene_seed)))
    if data.kind in ROOT_HINTS:
        return _existing_folder(data)
    raise ConfigError(f"data.kind={data.kind!r}: expected builtin, folder or path")


def load_scene_from_config(data: Mapping[str, Any]) -> SceneData:
    """Load the configured scene into working units (see :func:`dofnerf.data.llff.load_scene`).

    ``data`` is the ``data`` node of a config, or a plain mapping of its keys (the schema's defaults
    fill the rest), which may also say ``sparse_points_count``."""
    count = int(data.get(SPARSE_POINTS_COUNT_KEY, DEFAULT_COUNT)) if not OmegaConf.is_config(data) else DEFAULT_COUNT
    data = data_config(data)
    folder = scene_folder(data)
    layout = str(data.layout)
    # the sharp-reference and memory options exist for data=path (PathDataConfig); other kinds: its defaults
    aif_folder = data.get("aif_folder", PATH_DEFAULTS.aif_folder)
    sharp_every = data.get("sharp_every", PATH_DEFAULTS.sharp_every)
    holdout = int(data.holdout)
    if sharp_every is not None:
        if aif_folder is not None:
            raise ConfigError("data.aif_folder and data.sharp_every are two ways to give sharp references; set one")
        holdout = int(sharp_every)  # the sharp images are the held-out views
    budget_mb = float(data.get("max_image_memory_mb", PATH_DEFAULTS.max_image_memory_mb))
    factor = resolve_factor(folder, data.factor, layout, budget_mb, aif_folder)
    if data.factor == "auto":
        print(f"data.factor=auto: factor {factor} (images within data.max_image_memory_mb={budget_mb:g} MiB)")
    scene = load_scene(
        folder,
        layout=layout,
        factor=factor,
        holdout=holdout,
        train_mix=str(data.train_mix),
        ndc=bool(data.ndc),
        name=str(data.scene),
        aif_folder=None if aif_folder is None else str(aif_folder),
        sharp_every=None if sharp_every is None else int(sharp_every),
        photos_sharp=bool(data.get("photos_sharp", PATH_DEFAULTS.photos_sharp)),
    )
    # data.sparse_points: none | colmap (the folder's sparse_points.npz) | groundtruth (depth maps -> points)
    return attach_sparse_points(
        scene,
        folder,
        data.sparse_points,
        builtin=data.kind == "builtin",
        count=count,
        seed=int(data.scene_seed) if "scene_seed" in data else FOLDER_SPARSE_POINTS_SEED,
        holdout=int(data.holdout),
    )

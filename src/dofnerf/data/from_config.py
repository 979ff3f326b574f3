"""Build a scene from the ``data`` config group (built-in scene or a folder on disk)."""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from dofnerf.data.llff import load_scene, resolve_factor
from dofnerf.data.scene import SceneData
from dofnerf.data.scenes.generate import builtin_scene_path
from dofnerf.data.sparse import DEFAULT_COUNT, attach_sparse_points
from dofnerf.errors import ConfigError, DataError


#: data.max_image_memory_mb when a data config does not state it (MiB of decoded float32 images).
DEFAULT_BUDGET_MB = 2048


def scene_folder(data: Mapping[str, Any]) -> Path:
    """The folder of the configured scene; built-in scenes are generated into the cache once."""
    kind = data.get("kind")
    if kind == "builtin":
        return Path(
            builtin_scene_path(
                str(data["scene"]),
                width=int(data["width"]),
                height=int(data["height"]),
                num_views=int(data["num_views"]),
                seed=int(data.get("scene_seed", 0)),
            )
        )
    if kind == "folder":
        root = data.get("root")
        if root in (None, "", "???"):
            raise ConfigError(
                "data.root is not set: point it at the folder that holds your scenes "
                "(data.root=/path/to/dataset, or export DOFNERF_DATA=/path/to/dataset)"
            )
        folder = Path(str(root)).expanduser() / str(data["scene"])
        if not folder.is_dir():
            raise DataError(f"{folder}: scene folder not found (data.root={root}, data.scene={data['scene']})")
        return folder
    if kind == "path":
        root = data.get("root")
        if root in (None, "", "???"):
            raise ConfigError(
                "data.root is not set: data=path needs the scene folder, e.g. dofnerf-train data=path "
                "data.root=/path/to/scene (a folder with poses_bounds.npy and images/, as dofnerf-colmap writes)"
            )
        folder = Path(str(root)).expanduser()
        if not folder.is_dir():
            raise DataError(f"{folder}: scene folder not found (data.root)")
        return folder
    raise ConfigError(f"data.kind={kind!r}: expected builtin, folder or path")


def load_scene_from_config(data: Mapping[str, Any]) -> SceneData:
    """Load the configured scene into working units (see :func:`dofnerf.data.llff.load_scene`)."""
    folder = scene_folder(data)
    layout = str(data.get("layout", "triplet"))
    aif_folder = data.get("aif_folder")
    sharp_every = data.get("sharp_every")
    holdout = int(data.get("holdout", 8))
    if sharp_every is not None:
        if aif_folder is not None:
            raise ConfigError("data.aif_folder and data.sharp_every are two ways to give sharp references; set one")
        holdout = int(sharp_every)  # the sharp images are the held-out views
    factor = resolve_factor(folder, data.get("factor", 1), layout, float(data.get("max_image_memory_mb", DEFAULT_BUDGET_MB)),
                            aif_folder)
    if data.get("factor", 1) == "auto":
        print(f"data.factor=auto: factor {factor} (images within data.max_image_memory_mb="
              f"{data.get('max_image_memory_mb', DEFAULT_BUDGET_MB)} MiB)")
    scene = load_scene(
        folder,
        layout=layout,
        factor=factor,
        holdout=holdout,
        train_mix=str(data.get("train_mix", "alternate")),
        ndc=bool(data.get("ndc", True)),
        name=str(data["scene"]),
        aif_folder=None if aif_folder is None else str(aif_folder),
        sharp_every=None if sharp_every is None else int(sharp_every),
        photos_sharp=bool(data.get("photos_sharp", True)),
    )
    # data.sparse_points: none | colmap (the folder's sparse_points.npz) | groundtruth (depth maps -> points)
    return attach_sparse_points(
        scene,
        folder,
        data.get("sparse_points", "none"),
        builtin=data.get("kind") == "builtin",
        count=int(data.get("sparse_points_count", DEFAULT_COUNT)),
        seed=int(data.get("scene_seed", 0)),
        holdout=int(data.get("holdout", 8)),
    )

"""A procedural family of built-in scenes, for measuring how well the method generalises.

``proc-<seed>`` is a forward-facing scene drawn from a seeded random generator: a back wall at a random
depth, often a slanted floor, 2-6 textured objects (cut-out cards, some slanted, and spheres) at random
depths and places, overlapping so that they occlude each other, textures drawn from a pool, and one
lens per scene: one aperture for both shallow-DoF images of a view (``f4_obj`` focused near, ``f4_bak``
focused far, as the real-world DoF-NeRF dataset takes them with one f-number), sized so that the
largest circle of confusion over the scene reaches a drawn radius.

The family has three kinds of scene, fixed by the seed (``seed % 5``):

- ``shallow`` (0, 1, 2): largest CoC radius drawn in [1.5, 12] px at 128x96; ``f4_obj`` focused on a
  near or mid object, ``f4_bak`` on a mid or far one (or the wall).
- ``all_in_focus`` (3): largest CoC radius in [0.1, 0.35] px: defocus modelling should neither help
  nor hurt, and no image should be given a blur.
- ``small_region`` (4): the scene's content lies in a narrow depth band (cards on a wall) with one
  small object in front; both focus settings lie in the band, so only the small object (and the band a
  little) is blurred, by up to a radius drawn in [3, 10] px.

Seeds are split once and for all (:data:`TUNING_SEEDS`, :data:`EVALUATION_SEEDS`): defaults may be
chosen by looking at tuning scenes only; the documentation reports evaluation scenes. Radii are quoted
at the reference width of 128 px (they scale with the image width, as K does).
"""

from __future__ import annotations

import math
import re
from typing import Optional

import numpy as np

from dofnerf.data.scenes.catalog import (
    HORIZONTAL_FOV_DEG,
    REFERENCE_FOCAL_PX,
    SceneSpec,
    card,
    wall,
)
from dofnerf.data.scenes.geometry import MASKS, Primitive, Quad, Sphere
from dofnerf.errors import ConfigError

PROCEDURAL_PREFIX = "proc-"
"""Scene names of the family: ``proc-<seed>`` (``proc-0``, ``proc-101``, ...)."""
PROCEDURAL_NAME = re.compile(r"^proc-(\d{1,6})$")
TUNING_SEEDS: tuple[int, ...] = tuple(range(0, 10))
"""Seeds whose scenes defaults may be tuned on (10 scenes: 6 shallow, 2 all-in-focus, 2 small-region)."""
EVALUATION_SEEDS: tuple[int, ...] = tuple(range(100, 110))
"""Seeds that are only ever reported, never tuned on (10 scenes: 6 shallow, 2 all-in-focus, 2 small-region)."""
KINDS_BY_RESIDUE = {0: "shallow", 1: "shallow", 2: "shallow", 3: "all_in_focus", 4: "small_region"}
"""The scene kind of a seed, by ``seed % 5``."""
SHALLOW_MAX_COC_PX = (1.5, 12.0)
"""Range of the largest CoC radius (px at 128 wide) of a shallow scene, drawn log-uniformly."""
ALL_IN_FOCUS_MAX_COC_PX = (0.1, 0.35)
"""Range of the largest CoC radius of an all-in-focus scene."""
SMALL_REGION_MAX_COC_PX = (3.0, 10.0)
"""Range of the largest CoC radius (reached on the small front object) of a small-region scene."""
TEXTURE_POOL = ("astronaut", "coffee", "chelsea", "rocket", "colorwheel", "immunohistochemistry", "retina",
                "motorcycle", "brick", "gravel", "grass", "camera", "coins", "moon", "hubble_deep_field")
"""Textures the family draws from (scikit-image's bundled photographs, :mod:`.textures`)."""
LENS_SAMPLES = 256
"""Rays per blurred pixel whose CoC radius is beyond the ladder's last rung."""
COC_SAMPLE_LADDER = ((1.5, 48), (3.0, 96), (5.0, 160))
"""Fewer rays for small discs (:func:`~dofnerf.data.scenes.thinlens.render_adaptive`): about 7 rays per
pixel of disc area, at least 48."""
AA_SAMPLES = 32
"""Rays per pixel of the all-in-focus (f11) images (anti-aliasing; textures are prefiltered)."""
#: Seed salt, so that a procedural scene's draws do not coincide with other seeded streams.
_SALT = 0x0D0F
_TAN_HALF_FOV = math.tan(math.radians(HORIZONTAL_FOV_DEG) / 2.0)


def procedural_seed(name: str) -> Optional[int]:
    """The seed of a ``proc-<seed>`` name, or None for any other name."""
    match = PROCEDURAL_NAME.match(name)
    return int(match.group(1)) if match else None


def scene_kind(seed: int) -> str:
    """``shallow``, ``all_in_focus`` or ``small_region`` (see the module docstring)."""
    return KINDS_BY_RESIDUE[int(seed) % 5]


def family_names(seeds: tuple[int, ...] | list[int]) -> list[str]:
    """``proc-<seed>`` for each seed."""
    return [f"{PROCEDURAL_PREFIX}{int(s)}" for s in seeds]


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _texture(rng: np.random.Generator, used: list[str]) -> str:
    free = [t for t in TEXTURE_POOL if t not in used] or list(TEXTURE_POOL)
    name = str(rng.choice(free))
    used.append(name)
    return name


def _object(rng: np.random.Generator, z: float, used: list[str], *, size_fraction: tuple[float, float]) -> Primitive:
    """One object (card, slanted card or sphere) at depth ``z``, placed inside the view."""
    half_w = _TAN_HALF_FOV * z
    half_h = 0.75 * half_w
    size = rng.uniform(*size_fraction) * 2.0 * half_w
    cx = rng.uniform(-0.7, 0.7) * half_w
    cy = rng.uniform(-0.6, 0.6) * half_h
    texture = _texture(rng, used)
    shape = rng.random()
    if shape < 0.25:
        radius = 0.5 * size
        return Sphere((cx, cy, -(z + radius)), radius, texture, highlight=float(rng.choice([0.0, 1.0, 3.0])))
    aspect = rng.uniform(0.7, 1.4)
    width, height = size, size / aspect
    if shape < 0.5:  # a card turned about its vertical axis: depth varies across it
        angle = math.radians(rng.uniform(25.0, 55.0)) * (1 if rng.random() < 0.5 else -1)
        edge_u = (width * math.cos(angle), 0.0, width * math.sin(angle))
        origin = (cx - edge_u[0] / 2.0, cy - height / 2.0, -z - edge_u[2] / 2.0)
        return Quad(origin, edge_u, (0.0, height, 0.0), texture)
    mask = str(rng.choice(MASKS))
    return card((cx, cy, -z), width, height, texture, mask=mask)


def _coc_extreme(disparity_lo: float, disparity_hi: float, focus_disparities: tuple[float, ...]) -> float:
    """Largest |d - d_F| over [lo, hi] and the focus disparities (the CoC radius per unit K)."""
    return max(max(abs(disparity_hi - f), abs(f - disparity_lo)) for f in focus_disparities)


def procedural_spec(seed: int) -> SceneSpec:
    """The scene ``proc-<seed>`` (see the module docstring); same seed, same scene."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or int(seed) < 0:
        raise ConfigError(f"procedural scene seed {seed!r}: expected a non-negative integer")
    seed = int(seed)
    kind = scene_kind(seed)
    rng = np.random.default_rng([_SALT, seed])
    used: list[str] = []
    primitives: list[Primitive] = []
    if kind == "small_region":
        wall_z = rng.uniform(4.0, 9.0)
        band = (0.82 * wall_z, wall_z)
        for _ in range(int(rng.integers(2, 4))):
            primitives.append(_object(rng, rng.uniform(*band), used, size_fraction=(0.2, 0.4)))
        front_z = rng.uniform(1.3, 0.45 * wall_z)
        primitives.append(_object(rng, front_z, used, size_fraction=(0.08, 0.14)))
        near_z = front_z
        focus_obj, focus_bak = band[0], wall_z
    else:
        near_z = rng.uniform(1.2, 3.0)
        wall_z = min(30.0, near_z * _log_uniform(rng, 2.5, 10.0))
        count = int(rng.integers(2, 7))
        depths = sorted([near_z] + [_log_uniform(rng, near_z, 0.85 * wall_z) for _ in range(count - 1)])
        for z in depths:
            primitives.append(_object(rng, z, used, size_fraction=(0.18, 0.45)))
        planes = depths + [wall_z]
        # focus near or mid (f4_obj), mid or far (f4_bak)
        focus_obj = float(planes[int(rng.integers(0, max(1, len(planes) // 2)))])
        far_choices = [z for z in planes if z > 1.5 * focus_obj] or [wall_z]
        focus_bak = float(far_choices[int(rng.integers(len(far_choices) // 2, len(far_choices)))])
    if rng.random() < 0.5 and kind != "small_region":
        floor_y = -0.75 * _TAN_HALF_FOV * near_z - 0.05
        primitives.append(Quad((-2.0 * wall_z * _TAN_HALF_FOV, floor_y, -0.8 * near_z),
                               (4.0 * wall_z * _TAN_HALF_FOV, 0.0, 0.0), (0.0, 0.0, -(wall_z - 0.8 * near_z)),
                               _texture(rng, used)))
        near_z = 0.8 * near_z
    primitives.append(wall(wall_z, _texture(rng, used), aspect=float(rng.uniform(1.0, 1.5)), margin=1.5))

    # one aperture for both shallow-DoF images, so that the largest CoC radius over the scene is the drawn one
    lo = {"shallow": SHALLOW_MAX_COC_PX, "all_in_focus": ALL_IN_FOCUS_MAX_COC_PX,
          "small_region": SMALL_REGION_MAX_COC_PX}[kind]
    max_coc_px = _log_uniform(rng, *lo)
    extreme = _coc_extreme(1.0 / wall_z, 1.0 / near_z, (1.0 / focus_obj, 1.0 / focus_bak))
    K = max_coc_px / extreme
    aperture = 2.0 * K / REFERENCE_FOCAL_PX
    description = (f"procedural {kind}: {len(primitives)} surfaces, z={near_z:.2f}..{wall_z:.2f}, "
                   f"focus {focus_obj:.2f} / {focus_bak:.2f}, largest CoC {max_coc_px:.2f} px at 128 wide")
    return SceneSpec(
        name=f"{PROCEDURAL_PREFIX}{seed}",
        description=description,
        primitives=tuple(primitives),
        aperture_diameter=aperture,
        focus_obj=focus_obj,
        focus_bak=focus_bak,
        lens_samples=LENS_SAMPLES,
        aa_samples=AA_SAMPLES,
        coc_sample_ladder=COC_SAMPLE_LADDER,
        extras={"kind": kind, "max_coc_px_at_128": max_coc_px, "K_px_at_128": K},
    )

"""The named built-in scenes.

Every scene is forward-facing: cameras on a small plane at z = 0, all looking down -z (parallel
optical axes), horizontal field of view 50 degrees at any image size (focal_px = 1.0723 * width).
Surfaces are emissive, view-independent and textured with the photographs scikit-image ships. Each
scene fixes its two shallow-DoF lenses: one aperture diameter D, focused at ``focus_obj`` (the
``f4_obj`` image: foreground sharp) and at ``focus_bak`` (``f4_bak``: background sharp). K quoted
below is focal_px * D / 2 at 128 x 96 (it scales with the width); a CoC radius is K |1/z - 1/F| px.

- ``cards`` (default): layered cut-out cards (the astronaut on a disc at z = 2, chelsea on a horse
  silhouette at z = 2.2, the rocket on a flower at z = 3.5) in front of the coffee photograph on a wall
  at z = 6. K = 18 px: the out-of-focus layer is blurred by about 6 px (wall when focused at 2, front
  cards when focused at 6): occlusion edges and strong, unambiguous defocus.
- ``floor``: a slanted brick floor from z = 1 to 14 (continuous depth) carrying two textured spheres
  (z = 3 and 5.5) and a standing astronaut card (z = 8), gravel wall behind. K = 14 px; focus 3 / 8.
- ``deep``: a wide depth range, z = 1.2 to 30: small cut-out cards at 1.2 and 2.5, a sphere at 6, a
  card at 12 and the camera photograph at 30. K = 8 px; focus 1.2 / 12 (about 6 px at the far ends).
- ``highlights``: specular-like bright spots on dark: the Hubble deep field (gain 3, stars saturate)
  on a wall at z = 7 and three near-black glossy spheres with baked highlights (peak radiance 8x
  white) at z = 2.2-3. K = 14 px; focus 2.5 / 7: highlights spread into bright bokeh discs.
- ``flat``: nearly planar: cards at z = 5.0, 5.15 and 5.3 on a wall at 5.5. K = 14 px, focus 5 / 5.5:
  the largest CoC radius is 0.25 px, so defocus barely matters (DoF modelling should neither help nor
  hurt).
- ``hard``: large black regions, small very bright highlights, very strong blur: tiny emissive discs
  (20x white) and a glossy sphere in the dark at z = 4-10, a coins card at z = 1.5 in front.
  K = 24 px: the background is spread by up to 13.6 px when the coins are in focus.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from dofnerf.data.scenes.geometry import Primitive, Quad, Sphere, Vec3
from dofnerf.errors import ConfigError

HORIZONTAL_FOV_DEG = 50.0
"""Horizontal field of view of every built-in camera."""
DEFAULT_SCENE = "cards"


def focal_px_for_width(width: int) -> float:
    """Focal length in pixels giving :data:`HORIZONTAL_FOV_DEG` across ``width`` pixels."""
    return width / (2.0 * math.tan(math.radians(HORIZONTAL_FOV_DEG) / 2.0))


REFERENCE_FOCAL_PX = focal_px_for_width(128)
"""Focal length at the default width, used to express each scene's aperture as a K at 128 x 96."""


def aperture_for_k(k_px_at_128: float) -> float:
    """Aperture diameter (scene units) giving K = ``k_px_at_128`` pixels per unit disparity at 128 wide."""
    return 2.0 * k_px_at_128 / REFERENCE_FOCAL_PX


@dataclass(frozen=True)
class SceneSpec:
    """A named scene: geometry, the two shallow-DoF lenses and the camera plane.

    Attributes:
        name, description: the catalogue entry (description: one line).
        primitives: the surfaces (world units; cameras at z = 0 look down -z).
        aperture_diameter: D of both shallow-DoF images (scene units).
        focus_obj, focus_bak: focus distances of ``f4_obj`` and ``f4_bak``.
        baseline: (x, y) extent of the camera grid.
        lens_samples: default rays per out-of-focus pixel.
        aa_samples: default rays per pixel of the all-in-focus images.
        background: linear radiance where no surface is hit.
        coc_sample_ladder: ``(radius_px, rays)`` rungs: blurred pixels whose CoC radius is at most a
            rung's radius get that many rays instead of ``lens_samples`` (empty: all get ``lens_samples``;
            see :func:`~dofnerf.data.scenes.thinlens.render_adaptive`).
    """

    name: str
    description: str
    primitives: tuple[Primitive, ...]
    aperture_diameter: float
    focus_obj: float
    focus_bak: float
    baseline: tuple[float, float] = (0.4, 0.3)
    lens_samples: int = 256
    aa_samples: int = 64
    background: Vec3 = (0.0, 0.0, 0.0)
    coc_sample_ladder: tuple[tuple[float, int], ...] = ()
    extras: dict = field(default_factory=dict, compare=False)


def card(centre: tuple[float, float, float], width: float, height: float, texture: str | None, **kw) -> Quad:
    """Fronto-parallel quad centred at ``centre`` (z negative: in front of the cameras)."""
    cx, cy, cz = centre
    return Quad((cx - width / 2, cy - height / 2, cz), (width, 0.0, 0.0), (0.0, height, 0.0), texture, **kw)


def wall(z: float, texture: str | None, aspect: float = 4 / 3, margin: float = 1.0, **kw) -> Quad:
    """A backdrop at depth ``z`` large enough to fill every view (with lens offsets)."""
    half_w = z * math.tan(math.radians(HORIZONTAL_FOV_DEG) / 2) + margin
    half_h = max(half_w / aspect, half_w * 0.75)
    return card((0.0, 0.0, -z), 2 * half_w, 2 * half_h, texture, **kw)


def _cards() -> SceneSpec:
    return SceneSpec(
        name="cards",
        description="layered cut-out cards (z=2, 2.2, 3.5) before a photo wall (z=6); ~6 px blur off focus",
        primitives=(
            card((-0.42, -0.08, -2.0), 0.72, 0.72, "astronaut", mask="disk"),
            card((0.42, -0.32, -2.2), 0.80, 0.656, "chelsea", mask="horse"),
            card((0.55, 0.45, -3.5), 1.3, 1.3, "rocket", mask="flower"),
            card((-1.1, 0.55, -3.5), 1.0, 0.75, "colorwheel"),
            wall(6.0, "coffee", aspect=1.5),
        ),
        aperture_diameter=aperture_for_k(18.0),
        focus_obj=2.0,
        focus_bak=6.0,
    )


def _floor() -> SceneSpec:
    floor_y = -0.8
    return SceneSpec(
        name="floor",
        description="slanted brick floor (z=1..14) with spheres at z=3, 5.5 and a card at z=8",
        primitives=(
            Quad((-4.0, floor_y, -1.0), (8.0, 0.0, 0.0), (0.0, 0.0, -13.0), "brick", crop=(0.0, 0.0, 1.0, 1.0)),
            Sphere((-0.45, floor_y + 0.42, -3.0), 0.42, "colorwheel", highlight=1.5),
            Sphere((0.9, floor_y + 0.65, -5.5), 0.65, "immunohistochemistry", highlight=1.0),
            card((-0.2, floor_y + 0.8, -8.0), 1.6, 1.6, "astronaut"),
            wall(14.0, "gravel", margin=2.0),
        ),
        aperture_diameter=aperture_for_k(14.0),
        focus_obj=3.0,
        focus_bak=8.0,
    )


def _deep() -> SceneSpec:
    return SceneSpec(
        name="deep",
        description="wide depth range z=1.2..30: cards at 1.2, 2.5, 12, a sphere at 6, photo at 30",
        primitives=(
            card((-0.22, -0.12, -1.2), 0.32, 0.32, "immunohistochemistry", mask="disk"),
            card((0.55, 0.15, -2.5), 0.8, 0.6, "chelsea"),
            Sphere((-0.9, 0.4, -6.0), 0.9, "colorwheel", highlight=1.0),
            card((2.0, -2.2, -12.0), 3.2, 3.2, "rocket", mask="flower"),
            wall(30.0, "camera", aspect=1.0, margin=3.0),
        ),
        aperture_diameter=aperture_for_k(8.0),
        focus_obj=1.2,
        focus_bak=12.0,
        baseline=(0.25, 0.18),
    )


def _highlights() -> SceneSpec:
    dark = (0.03, 0.03, 0.045)
    return SceneSpec(
        name="highlights",
        description="bright small highlights on dark: Hubble field wall (z=7, gain 3), glossy dark spheres",
        primitives=(
            Sphere((-0.45, -0.1, -2.2), 0.3, None, color=dark, highlight=8.0, highlight_sharpness=120.0),
            Sphere((0.35, 0.25, -2.6), 0.28, None, color=(0.08, 0.02, 0.02), highlight=8.0, highlight_sharpness=120.0),
            Sphere((0.6, -0.4, -3.0), 0.35, None, color=(0.02, 0.04, 0.08), highlight=8.0, highlight_sharpness=120.0),
            card((-0.9, 0.5, -3.0), 0.6, 0.6, "moon", mask="disk", gain=1.5),
            wall(7.0, "hubble_deep_field", aspect=1.147, gain=3.0),
        ),
        aperture_diameter=aperture_for_k(14.0),
        focus_obj=2.5,
        focus_bak=7.0,
        lens_samples=400,
    )


def _flat() -> SceneSpec:
    return SceneSpec(
        name="flat",
        description="nearly planar (z=5..5.5): cards on a wall; CoC at most 0.25 px, defocus barely matters",
        primitives=(
            card((-0.8, 0.2, -5.0), 1.4, 1.4, "astronaut", mask="disk"),
            card((0.9, -0.3, -5.15), 1.6, 1.07, "coffee"),
            card((0.1, 0.9, -5.3), 1.5, 1.0, "chelsea", mask="flower"),
            wall(5.5, "brick", aspect=1.0, margin=1.5),
        ),
        aperture_diameter=aperture_for_k(14.0),
        focus_obj=5.0,
        focus_bak=5.5,
    )


def _hard() -> SceneSpec:
    spots = []
    # tiny emissive discs at several depths in the dark (deterministic layout)
    for k in range(14):
        angle = 2.399963 * k  # golden angle spiral
        radius = 0.25 + 0.085 * k
        z = 6.0 + 4.0 * ((k * 0.618034) % 1.0)
        x, y = radius * math.cos(angle) * z / 4.0, 0.7 * radius * math.sin(angle) * z / 4.0
        color = ((1.0, 0.85, 0.6), (0.6, 0.8, 1.0), (1.0, 1.0, 1.0))[k % 3]
        spots.append(card((x, y, -z), 0.024 * z, 0.024 * z, None, color=color, gain=20.0, mask="disk"))
    return SceneSpec(
        name="hard",
        description="black void, tiny 20x-white lights (z=6..10), coins card at z=1.5; blur up to 13.6 px",
        primitives=(
            card((-0.25, -0.2, -1.5), 0.6, 0.47, "coins"),
            Sphere((0.5, 0.25, -4.0), 0.35, None, color=(0.02, 0.02, 0.02), highlight=15.0, highlight_sharpness=200.0),
            *spots,
        ),
        aperture_diameter=aperture_for_k(24.0),
        focus_obj=1.5,
        focus_bak=10.0,
        lens_samples=1024,
        aa_samples=256,
    )


_BUILDERS = {"cards": _cards, "floor": _floor, "deep": _deep, "highlights": _highlights, "flat": _flat, "hard": _hard}
SCENE_NAMES: tuple[str, ...] = tuple(_BUILDERS)
"""Names of the built-in scenes (``cards`` is the default)."""


def is_builtin_scene(name: str) -> bool:
    """Whether ``name`` is a named built-in scene or a member of the procedural family (``proc-<seed>``)."""
    from dofnerf.data.scenes.procedural import procedural_seed

    return name in _BUILDERS or procedural_seed(str(name)) is not None


def get_scene_spec(name: str) -> SceneSpec:
    """The named scene, or the procedural scene ``proc-<seed>``; ConfigError listing the known names
    for an unknown one."""
    from dofnerf.data.scenes.procedural import procedural_seed, procedural_spec

    seed = procedural_seed(str(name))
    if seed is not None:
        return procedural_spec(seed)
    if name not in _BUILDERS:
        raise ConfigError(f"name={name!r} is not a built-in scene; known scenes: {', '.join(SCENE_NAMES)}, "
                          "or proc-<seed> (the procedural family)")
    return _BUILDERS[name]()


def list_scenes() -> list[tuple[str, str]]:
    """(name, one-line description) of every built-in scene."""
    return [(name, _BUILDERS[name]().description) for name in SCENE_NAMES]

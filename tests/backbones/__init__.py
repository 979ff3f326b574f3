"""Shared settings of the backbone tests (also used by the fit-check tests)."""

from dofnerf.api import SceneInfo

TINY = dict(
    resolutions=[9, 17],
    base_resolution=5,
    upsample_steps=[5, 10],
    density_features=4,
    appearance_features=4,
    density_hidden=8,
    hidden=16,
    dir_freqs=1,
    num_coarse_samples=16,
    num_samples=8,
    level_sample_fractions=[],  # the final counts at every level (test_level_sample_fractions)
    sampler="proposal",  # the tests of the proposal path; sampler="field" where they say so
    proposal_resolution=9,
    proposal_features=4,
    proposal_hidden=8,
    occupancy_resolution=8,
    occupancy_update_every=4,
    occupancy_warmup_steps=1000,
)


def scene_info(num_images: int = 4) -> SceneInfo:
    return SceneInfo(ndc=True, near=0.0, far=1.0, ndc_near=1.0,
                     scene_bbox=((-1.0, -1.0, -1.0), (1.0, 1.0, 1.0)), num_images=num_images)

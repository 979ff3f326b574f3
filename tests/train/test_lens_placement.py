"""Where the lens search probes each image (lens.init_placement): the fixed grid, and the depth-guided
placement that finds a small object in front of a flat background wherever it is."""

from __future__ import annotations

import pytest
import torch

from dofnerf.train.lens_search import (
    PLACEMENT_MAX_OVERLAP,
    PLACEMENT_STRIDE_PX,
    depth_anchors,
    probe_anchors,
)

H, W, P = 96, 128, 32


def _coarse(disparity: torch.Tensor, stride: int = PLACEMENT_STRIDE_PX) -> torch.Tensor:
    """What the coarse render sees of a full-resolution disparity map: every stride-th pixel."""
    return disparity[::stride, ::stride]


def _covers(anchor: tuple[int, int], y0: int, y1: int, x0: int, x1: int) -> bool:
    y, x = anchor
    return y < y1 and y + P > y0 and x < x1 and x + P > x0


def test_the_grid_misses_a_small_central_object_that_the_depth_placement_probes():
    disparity = torch.full((H, W), 0.2)
    disparity[40:56, 56:72] = 0.6  # a 16 px object in the middle band, in front of a flat background
    grid = probe_anchors(H, W, P, 6)
    assert not any(_covers(a, 40, 56, 56, 72) for a in grid)  # 2 rows x 3 columns leave rows 32-63 out
    chosen = depth_anchors(_coarse(disparity), PLACEMENT_STRIDE_PX, H, W, P, 6)
    assert len(chosen) == 6
    assert _covers(chosen[0], 40, 56, 56, 72)
    assert all(0 <= y <= H - P and 0 <= x <= W - P for y, x in chosen)


def test_chosen_patches_overlap_at_most_the_limit_and_the_grid_fills_up():
    disparity = torch.full((H, W), 0.2)
    disparity[:, 60:] = 0.5  # one vertical depth edge: every patch across it scores the same range
    chosen = depth_anchors(_coarse(disparity), PLACEMENT_STRIDE_PX, H, W, P, 6)
    limit = PLACEMENT_MAX_OVERLAP * P
    edge = [a for a in chosen if _covers(a, 0, H, 59, 61)]
    assert edge, chosen
    for i, (y0, x0) in enumerate(edge):
        for y1, x1 in edge[i + 1:]:
            assert abs(y0 - y1) >= P - limit or abs(x0 - x1) >= P - limit, (edge, limit)
    assert len(chosen) == 6 and len(set(chosen)) == 6


def test_a_flat_image_gets_patches_spread_over_it():
    chosen = depth_anchors(torch.full((H // PLACEMENT_STRIDE_PX, W // PLACEMENT_STRIDE_PX), 0.3),
                           PLACEMENT_STRIDE_PX, H, W, P, 6)
    assert len(set(chosen)) == 6
    rows = {y for y, _ in chosen}
    assert max(rows) - min(rows) >= P  # not all stacked along the top edge


@pytest.mark.slow
def test_a_run_with_the_depth_placement_searches_the_lens(tmp_path):
    from dofnerf.config import compose
    from dofnerf.runs.run import train_run

    from tests.integration.conftest import smoke_overrides

    metrics = train_run(compose(smoke_overrides(tmp_path, "lens.init_placement=depth")))
    assert metrics["status"] == "finished" and metrics["lens_search_seconds"] > 0
    assert len(metrics["lens"]["init"]) >= 1


def test_an_unknown_placement_is_a_config_error_naming_the_key():
    from dofnerf.config import compose, validate_train_config
    from dofnerf.errors import ConfigError

    with pytest.raises(ConfigError, match="lens.init_placement"):
        validate_train_config(compose(["lens.init_placement=saliency"]))

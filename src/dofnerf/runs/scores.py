"""Image scores: PSNR and SSIM (torchmetrics), LPIPS (the lpips package), and PSNR of a batch MSE.

LPIPS needs ImageNet backbone weights (AlexNet by default, VGG by config) that torchvision downloads at
run time; these machines cannot download. :class:`LpipsScorer` looks for them in the local torch hub
cache first; where they are missing it records ``None`` (null in metrics.json) and prints one notice
saying where to put the file. It never scores with untrained weights.
"""

from __future__ import annotations

import contextlib
import io
import math
import os
import sys
from pathlib import Path
from typing import Optional

import torch
import torchvision.models as tvm
from torch import Tensor
from torchmetrics.functional.image import peak_signal_noise_ratio, structural_similarity_index_measure

#: Smallest MSE turned into a PSNR by :func:`psnr_from_mse`: guards log10(0) for a perfectly fitted
#: batch (the PSNR shown is then capped at 100 dB).
PSNR_MIN_MSE = 1e-10

#: torchvision weights enum member of each LPIPS backbone.
_LPIPS_WEIGHTS = {"alex": ("AlexNet_Weights", "IMAGENET1K_V1"), "vgg": ("VGG16_Weights", "IMAGENET1K_V1")}


def psnr(prediction: Tensor, target: Tensor) -> float:
    """PSNR in dB of (H, W, 3) images in [0, 1] (torchmetrics, data_range 1)."""
    return float(peak_signal_noise_ratio(prediction.detach().clamp(0, 1).double(), target.double(), data_range=1.0))


def psnr_from_mse(mse: float) -> float:
    """PSNR (dB) of an MSE of colours in [0, 1] (a training batch's, for the progress bar and the logs),
    capped at 100 dB (:data:`PSNR_MIN_MSE`)."""
    return -10.0 * math.log10(max(float(mse), PSNR_MIN_MSE))


def ssim(prediction: Tensor, target: Tensor) -> float:
    """SSIM of (H, W, 3) images in [0, 1] (torchmetrics, Gaussian window 11, sigma 1.5)."""
    p = prediction.clamp(0, 1).permute(2, 0, 1)[None].double()
    t = target.permute(2, 0, 1)[None].double()
    return float(structural_similarity_index_measure(p, t, data_range=1.0))


def lpips_weights_path(net: str) -> Path:
    """Where torchvision looks for the ImageNet weights of LPIPS backbone ``net`` (torch hub cache)."""
    enum_name, member = _LPIPS_WEIGHTS[net]
    url = getattr(getattr(tvm, enum_name), member).url
    return Path(torch.hub.get_dir()) / "checkpoints" / os.path.basename(url)


class LpipsScorer:
    """LPIPS with the lpips package, or None when the backbone weights are not available locally.

    Args:
        net: "alex" (default, the lpips package default) or "vgg".
        device: where to run it.
    """

    def __init__(self, net: str = "alex", device: str | torch.device = "cpu", *, quiet: bool = False) -> None:
        if net not in _LPIPS_WEIGHTS:
            raise ValueError(f"lpips net must be one of {sorted(_LPIPS_WEIGHTS)}, got {net!r}")
        self.net_name = net
        self.device = torch.device(device)
        self.model = None
        self.unavailable_reason: Optional[str] = None
        path = lpips_weights_path(net)
        if not path.is_file():
            self.unavailable_reason = (
                f"LPIPS ({net}) not computed: ImageNet weights not found at {path}; "
                f"put {path.name} there (torchvision's file) to enable it. LPIPS is recorded as null."
            )
            if not quiet:
                print(f"notice: {self.unavailable_reason}", file=sys.stderr)
            return
        import lpips  # imported only where its weights exist: it loads torchvision's models on import

        with contextlib.redirect_stdout(io.StringIO()):
            self.model = lpips.LPIPS(net=net, verbose=False).to(self.device).eval()

    @property
    def available(self) -> bool:
        return self.model is not None

    @torch.no_grad()
    def __call__(self, prediction: Tensor, target: Tensor) -> Optional[float]:
        """LPIPS distance of (H, W, 3) images in [0, 1]; None when unavailable."""
        if self.model is None:
            return None
        p = prediction.clamp(0, 1).permute(2, 0, 1)[None].float().to(self.device) * 2 - 1
        t = target.permute(2, 0, 1)[None].float().to(self.device) * 2 - 1
        return float(self.model(p, t).item())


def mean_or_none(values: list[Optional[float]]) -> Optional[float]:
    """Mean of the values, or None if any is None (a metric that could not be computed)."""
    if not values or any(v is None for v in values):
        return None
    return float(sum(values) / len(values))

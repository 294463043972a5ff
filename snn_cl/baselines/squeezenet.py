"""A SqueezeNet-style person detector of the SNN's weight budget (the paper's CNN baselines, sec. ``expres``).

The paper compares its 514 KB SNN with "a SqueezeNet-based CNN", "using ~500 KB of weight memory",
trained offline on RGB frames or on DVS frames.  No stock SqueezeNet is that small at 32-bit
floats: torchvision's ``squeezenet1_0`` / ``squeezenet1_1`` hold 1.25 M / 1.24 M parameters (~4.9 MB);
SqueezeNet's "< 0.5 MB" figure needs 6-bit Deep Compression.  So this network keeps SqueezeNet's
building block (torchvision's :class:`~torchvision.models.squeezenet.Fire`: squeeze 1x1, then
expand 1x1 + 3x3, concatenated) and its early down-sampling, and cuts the rest:

* the stem is one 3x3 / 2 convolution with 64 filters (as ``squeezenet1_1``), then max-pool 3 / 2;
* four Fire modules instead of eight: ``Fire(16, 64 + 64)`` x 2, max-pool, ``Fire(32, 128 + 128)`` x 2
  (``squeezenet1_1``'s first four); its last four (48/64 squeeze, 192/256 expand) hold 602 k of its
  1.24 M parameters (49 %);
* no ImageNet classifier (the 512 -> 1000 1x1 convolution, another 513 k, 42 %): a detection head of
  one 3x3 convolution with five outputs per cell (CenterNet's person heatmap, box width and height,
  sub-cell centre offset; :mod:`snn_cl.baselines.centernet`) at output stride 8.

131,941 parameters with 3 input channels (RGB), 131,365 with 2 (DVS ON/OFF counts): 528 KB and
525 KB of float32 weights, within 10 % of the paper's 500 KB and of the SNN's 514 KB.  No pretrained
weights are used (none can be fetched here, and ImageNet features would not apply to DVS frames):
both are trained from scratch on the learning sequence (:mod:`snn_cl.baselines.train`).
"""

from __future__ import annotations

import torch
from torch import nn
from torchvision.models.squeezenet import Fire

__all__ = ["SqueezeCenterNet", "squeeze_centernet", "HEAD_CHANNELS"]

HEAD_CHANNELS = 5  # heatmap logit, log box width, log box height, centre offset x, y (CenterNet)


class SqueezeCenterNet(nn.Module):
    """Fire-module backbone + CenterNet head; ``forward(x [B, C, H, W])`` gives ``[B, 5, h, w]``, h x w ~ H/8 x W/8.

    For the network input 130 x 173 the head is 16 x 21 (:meth:`output_size`).

    Channel 0 is the person-centre heatmap's logit, 1-2 the box's log width and height in output
    cells, 3-4 the centre's offset inside its cell (:func:`snn_cl.baselines.centernet.decode`).
    """

    stride = 8

    def __init__(
        self,
        in_channels: int = 3,
        stem_channels: int = 64,
        fires: tuple = ((16, 64, 64), (16, 64, 64), "pool", (32, 128, 128), (32, 128, 128)),
    ):
        super().__init__()
        layers: list[nn.Module] = [
            nn.Conv2d(in_channels, stem_channels, 3, stride=2, padding=1),
            nn.ReLU(inplace=True),
            nn.MaxPool2d(3, 2, ceil_mode=True),
        ]
        channels = stem_channels
        for spec in fires:
            if spec == "pool":
                layers.append(nn.MaxPool2d(3, 2, ceil_mode=True))
                continue
            squeeze, expand1, expand3 = spec
            layers.append(Fire(channels, squeeze, expand1, expand3))
            channels = expand1 + expand3
        self.in_channels = in_channels
        self.features = nn.Sequential(*layers)
        self.head = nn.Conv2d(channels, HEAD_CHANNELS, 3, padding=1)
        # CenterNet's prior: the heatmap starts at p = 0.1 everywhere, so the focal loss of the
        # (mostly empty) first batches does not swamp the size and offset terms
        nn.init.constant_(self.head.bias, 0.0)
        with torch.no_grad():
            self.head.bias[0] = -2.19

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.features(x))

    def parameter_bytes(self) -> int:
        """Bytes of the weights as stored (float32: 4 per parameter); the paper's "weight memory"."""
        return sum(p.numel() * p.element_size() for p in self.parameters())

    def output_size(self, height: int, width: int) -> tuple[int, int]:
        """The head's ``(rows, columns)`` for an input of ``height x width``."""
        with torch.no_grad():
            out = self.features(torch.zeros(1, self.in_channels, height, width))
        return int(out.shape[-2]), int(out.shape[-1])


def squeeze_centernet(in_channels: int = 3) -> SqueezeCenterNet:
    """The baseline of the paper's comparison (sec. ``expres``, Fig. ``comparefin``): ~500 KB of weights.

    ``in_channels=3`` for RGB frames (the paper's "CNN-RGB"), ``2`` for DVS frames (per-polarity
    event counts, "CNN-DVS").  What was cut from SqueezeNet and why: the module docstring.
    """
    return SqueezeCenterNet(in_channels)

"""A small pillar scene-flow network in plain PyTorch, in the family of FastFlow3D and DeFlow.

Points of both frames are scattered into a bird's-eye-view pillar grid (a per-point MLP,
max-pooled per pillar with ``scatter_reduce``), the two frames' pillar maps are stacked and
run through a small 2-D U-Net, and a per-point decoder reads each point of pc0 with the U-Net
features of its pillar and predicts its residual flow (m per frame, the motion left after the
ego motion, as OpenSceneFlow's models predict it).
"""

from __future__ import annotations

import warnings

import torch
from dataset import POINT_RANGE
from torch import Tensor, nn


def _block(c_in: int, c_out: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(c_in, c_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
        nn.Conv2d(c_out, c_out, 3, padding=1, bias=False),
        nn.BatchNorm2d(c_out),
        nn.ReLU(inplace=True),
    )


class UNet(nn.Module):
    """Three-level U-Net: ``widths[0]`` channels at full resolution, halved resolution and
    doubled channels per level; the output has ``widths[0]`` channels at full resolution."""

    def __init__(self, c_in: int, widths: tuple[int, int, int]):
        super().__init__()
        w0, w1, w2 = widths
        self.enc0, self.enc1, self.enc2 = _block(c_in, w0), _block(w0, w1), _block(w1, w2)
        self.pool = nn.MaxPool2d(2)
        self.up1 = nn.ConvTranspose2d(w2, w1, 2, stride=2)
        self.dec1 = _block(2 * w1, w1)
        self.up0 = nn.ConvTranspose2d(w1, w0, 2, stride=2)
        self.dec0 = _block(2 * w0, w0)

    def forward(self, x: Tensor) -> Tensor:
        e0 = self.enc0(x)
        e1 = self.enc1(self.pool(e0))
        e2 = self.enc2(self.pool(e1))
        d1 = self.dec1(torch.cat([self.up1(e2), e1], 1))
        return self.dec0(torch.cat([self.up0(d1), e0], 1))


class PillarFlowNet(nn.Module):
    """Residual scene flow of pc0 towards pc1 from BEV pillars.

    Parameters
    ----------
    point_range : 6 floats
        ``x_min, y_min, z_min, x_max, y_max, z_max`` (m); points must lie inside (the dataset
        crops them).
    voxel_size : float
        Pillar edge (m); the grid's sides must be multiples of ``4 * voxel_size``.
    point_features : int
        Channels of the per-point MLP and of each frame's pillar map.
    widths : 3 ints
        Channels of the U-Net levels.
    """

    def __init__(
        self,
        point_range=POINT_RANGE,
        voxel_size: float = 0.5,
        point_features: int = 16,
        widths: tuple[int, int, int] = (16, 32, 64),
    ):
        super().__init__()
        self.config = {
            "point_range": [float(v) for v in point_range],
            "voxel_size": float(voxel_size),
            "point_features": int(point_features),
            "widths": [int(w) for w in widths],
        }
        r = self.config["point_range"]
        nx, ny = (r[3] - r[0]) / voxel_size, (r[4] - r[1]) / voxel_size
        if abs(nx - round(nx)) > 1e-6 or abs(ny - round(ny)) > 1e-6:
            raise ValueError(f"voxel_size: {voxel_size} does not divide the point range {r}")
        self.nx, self.ny = int(round(nx)), int(round(ny))
        if self.nx % 4 or self.ny % 4:
            raise ValueError(f"voxel_size: the grid {self.nx} x {self.ny} must be divisible by 4")
        self.register_buffer("lo", torch.tensor(r[:3]), persistent=False)
        self.register_buffer(
            "span", torch.tensor([r[3] - r[0], r[4] - r[1], r[5] - r[2]]), persistent=False
        )
        self.voxel = float(voxel_size)
        c = int(point_features)
        self.point_net = nn.Sequential(
            nn.Linear(6, c), nn.ReLU(inplace=True), nn.Linear(c, c), nn.ReLU(inplace=True)
        )
        self.unet = UNet(2 * c, tuple(self.config["widths"]))
        w0 = self.config["widths"][0]
        self.decoder = nn.Sequential(
            nn.Linear(c + w0 + 3, 32), nn.ReLU(inplace=True), nn.Linear(32, 3)
        )
        # Near-zero flow at initialisation (a few cm), with weights that still pass gradients on.
        with torch.no_grad():
            self.decoder[-1].weight.mul_(0.1)
            self.decoder[-1].bias.zero_()

    def _pillars(
        self, points: list[Tensor]
    ) -> tuple[Tensor, list[Tensor], list[Tensor], list[Tensor]]:
        """BEV maps (B, C, ny, nx) of a list of clouds, and per cloud its points' features,
        flat pillar indices and offsets in their pillar."""
        cells = self.nx * self.ny
        feats, flat, offsets, sizes = [], [], [], []
        for b, p in enumerate(points):
            rel = p - self.lo
            ix = torch.clamp((rel[:, 0] / self.voxel).long(), 0, self.nx - 1)
            iy = torch.clamp((rel[:, 1] / self.voxel).long(), 0, self.ny - 1)
            centre = torch.stack([ix, iy], 1).to(p.dtype) * self.voxel + 0.5 * self.voxel
            off = torch.cat(
                [(rel[:, :2] - centre) / self.voxel, rel[:, 2:3] / self.span[2] - 0.5], 1
            )
            x = torch.cat([rel / self.span - 0.5, off], 1)
            feats.append(x)
            offsets.append(off)
            flat.append(b * cells + iy * self.nx + ix)
            sizes.append(len(p))
        f = self.point_net(torch.cat(feats))
        idx = torch.cat(flat)
        grid = f.new_zeros(len(points) * cells, f.shape[1])
        with warnings.catch_warnings():  # torch 1.13: "scatter_reduce() is in beta"
            warnings.simplefilter("ignore", UserWarning)
            grid = grid.scatter_reduce(
                0, idx[:, None].expand_as(f), f, reduce="amax", include_self=True
            )
        bev = grid.view(len(points), self.ny, self.nx, -1).permute(0, 3, 1, 2)
        return bev, list(torch.split(f, sizes)), flat, offsets

    def forward(self, pc0: list[Tensor], pc1: list[Tensor]) -> list[Tensor]:
        """Residual flows (N0_i, 3) of the clouds ``pc0[i]`` (N0_i, 3) towards ``pc1[i]``
        (N1_i, 3), metres, all in frame t+1's sensor frame."""
        if len(pc0) != len(pc1) or not pc0:
            raise ValueError(
                f"pc0, pc1: expected lists of one length >= 1, got {len(pc0)} and {len(pc1)}"
            )
        bev0, f0, flat0, off0 = self._pillars(pc0)
        bev1, _, _, _ = self._pillars(pc1)
        out = self.unet(torch.cat([bev0, bev1], 1))
        cells = self.nx * self.ny
        table = out.permute(0, 2, 3, 1).reshape(len(pc0) * cells, -1)
        flows = []
        for f, idx, off in zip(f0, flat0, off0):
            flows.append(self.decoder(torch.cat([f, table[idx], off], 1)))
        return flows


def parameter_count(model: nn.Module) -> int:
    return sum(p.numel() for p in model.parameters())

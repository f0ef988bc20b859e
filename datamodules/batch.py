"""The one batch format: the points of all scenes concatenated, with offsets.

Point networks take :meth:`SceneBatch.padded` (B x N x C); sparse networks take
:meth:`SceneBatch.sparse` (integer voxel coordinates with a batch column). When the
datamodule voxelises (``voxel_size`` set), the points are already one per voxel.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import torch
from torch import Tensor

# The scene id of an evaluation item that only evens out DDP shards (datamodule.EpochSampler): its
# labels are IGNORE and it leaves no prediction row.
PADDING_ID = ""


@dataclass
class SceneBatch:
    xyz: Tensor  # float32 (P, 3), all scenes concatenated
    feats: Tensor  # float32 (P, C): rgb/255 - 0.5 with colour, (P, 0) without
    offsets: Tensor  # int64 (B + 1,): scene b owns rows offsets[b]:offsets[b+1]
    label: Tensor  # int64 (B,): class index 0..20 (= ScanNet id - 1), -100 when unknown
    sem: Tensor  # int64 (P,): semantic train ids 0..19, -100 ignored
    scene_id: list[str] = field(default_factory=list)
    voxel_size: float | None = None  # metres, when the points are one per voxel

    @property
    def batch_size(self) -> int:
        return len(self.offsets) - 1

    @property
    def counts(self) -> Tensor:
        return self.offsets[1:] - self.offsets[:-1]

    @property
    def batch_index(self) -> Tensor:
        """int64 (P,): the scene each point belongs to."""
        return torch.repeat_interleave(torch.arange(self.batch_size, device=self.xyz.device), self.counts)

    def to(self, device) -> SceneBatch:
        return SceneBatch(self.xyz.to(device), self.feats.to(device), self.offsets.to(device),
                          self.label.to(device), self.sem.to(device), self.scene_id, self.voxel_size)

    def padded(self) -> tuple[Tensor, Tensor, Tensor]:
        """(xyz B x N x 3, feats B x N x C, index B x N into the flat points).

        Scenes with fewer than N = max count points are padded by repeating their own points
        cyclically, which leaves max/mean pooling over a scene's points unchanged in
        expectation and exactly for max.
        """
        counts = self.counts
        n = int(counts.max())
        if bool((counts == n).all()):
            idx = torch.arange(len(self.xyz), device=self.xyz.device).view(self.batch_size, n)
        else:
            ar = torch.arange(n, device=self.xyz.device)
            idx = self.offsets[:-1, None] + ar[None, :] % counts[:, None]
        return self.xyz[idx], self.feats[idx], idx

    def sparse(self, voxel_size: float | None = None) -> tuple[Tensor, Tensor]:
        """(coords int32 P x 4 as [batch, i, j, k], feats P x C').

        Without colour the feature is a constant 1 (docs/facts.md section 7). Coordinates are
        floored voxel indices, shifted per scene so that they are non-negative.
        """
        vs = voxel_size or self.voxel_size
        if vs is None:
            raise ValueError("sparse view needs a voxel size")
        grid = torch.floor(self.xyz / vs).to(torch.int64)
        b = self.batch_index
        # Scenes are contiguous slices: a min per slice is far cheaper than a scatter-reduce.
        bounds = self.offsets.tolist()
        mins = torch.stack([grid[lo:hi].min(0).values for lo, hi in itertools.pairwise(bounds)])
        grid = grid - mins[b]
        coords = torch.cat([b[:, None], grid], dim=1).to(torch.int32)
        feats = self.feats if self.feats.shape[1] else torch.ones(len(self.xyz), 1, device=self.xyz.device)
        return coords, feats


def collate(samples: list[dict]) -> SceneBatch:
    """Samples are dicts of numpy/torch arrays: xyz (N,3), feats (N,C), sem (N,), label, scene_id."""
    xyz = [torch.as_tensor(s["xyz"], dtype=torch.float32) for s in samples]
    counts = torch.tensor([len(x) for x in xyz], dtype=torch.int64)
    offsets = torch.zeros(len(samples) + 1, dtype=torch.int64)
    offsets[1:] = torch.cumsum(counts, 0)
    return SceneBatch(
        xyz=torch.cat(xyz),
        feats=torch.cat([torch.as_tensor(s["feats"], dtype=torch.float32) for s in samples]),
        offsets=offsets,
        label=torch.tensor([int(s["label"]) for s in samples], dtype=torch.int64),
        sem=torch.cat([torch.as_tensor(s["sem"], dtype=torch.int64) for s in samples]),
        scene_id=[s["scene_id"] for s in samples],
        voxel_size=samples[0].get("voxel_size"),
    )

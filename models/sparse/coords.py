"""Coordinates of a sparse batch and the kernel maps between them.

Coordinates are int64 rows ``[b, x, y, z]`` in units of the finest voxel; at tensor stride
``s`` the spatial part is a multiple of ``s`` (MinkowskiEngine's convention), so a strided
conv from stride ``t`` to ``s * t`` maps every site to ``floor(x / (s t)) * (s t)``.

Lookups use one int64 key per site, a mixed-radix code of (b, x, y, z) whose radix leaves
``PAD`` empty voxels around the batch's bounding box. Shifting a site by a kernel offset is
then one addition in key space (no coordinate can wrap into a neighbouring row, column or
sample), and a kernel map is ``searchsorted`` of shifted keys into the sorted keys of the
other stride: no hash table and no Python loop over sites.
"""
from __future__ import annotations

import itertools
from dataclasses import dataclass, field

import torch
from torch import Tensor

# Kernel reach plus output stride must stay below this many voxels: ResNet14's conv5 (k3 s3 at
# stride 64) reaches 192 + 64 voxels, so 2048 leaves room while keeping radix**3 * batch far
# below 2**63 for any room-sized scene.
PAD = 2048
# Bound on the (offsets x sites) query block built at once, to cap the memory of big stems.
_QUERY_BLOCK = 1 << 23


def kernel_offsets(kernel_size: int, device=None) -> Tensor:
    """int64 (k**3, 3) offsets in units of the input stride, ordered like conv3d weights.

    Odd kernels are centred (-(k // 2) .. k // 2); even kernels start at the output site
    (0 .. k - 1), so that a k = 2, stride 2 kernel covers exactly one 2x2x2 block.
    """
    lo = -(kernel_size // 2) if kernel_size % 2 else 0
    r = range(lo, lo + kernel_size)
    return torch.tensor(list(itertools.product(r, r, r)), dtype=torch.int64, device=device).view(-1, 3)


@dataclass
class KernelMap:
    """Pairs (input row, output row) per kernel offset, concatenated offset after offset.

    Within one offset every input and every output row occurs at most once, which the
    convolution's scatter does not rely on but the spconv backend's pair format does.
    ``identity`` marks the offset whose pairs are (i, i) for all rows (the centre of a
    submanifold kernel), which the convolution applies as a plain matmul.
    """

    in_idx: Tensor  # int64 (M,)
    out_idx: Tensor  # int64 (M,)
    counts: list[int]  # pairs per offset, sum = M
    n_in: int
    n_out: int
    identity: int | None = None
    _split: tuple[tuple[Tensor, ...], tuple[Tensor, ...]] | None = field(default=None, repr=False)
    cache: dict = field(default_factory=dict, repr=False)  # per-backend derived formats

    @property
    def volume(self) -> int:
        return len(self.counts)

    def pairs(self) -> tuple[tuple[Tensor, ...], tuple[Tensor, ...]]:
        """(input rows per offset, output rows per offset), views into in_idx / out_idx."""
        if self._split is None:
            self._split = (torch.split(self.in_idx, self.counts), torch.split(self.out_idx, self.counts))
        return self._split

    def transposed(self) -> "KernelMap":
        """The same pairs read backwards: a transposed conv onto the input's sites."""
        key = "transposed"
        if key not in self.cache:
            self.cache[key] = KernelMap(self.out_idx, self.in_idx, self.counts, self.n_out, self.n_in,
                                        self.identity)
        return self.cache[key]


class CoordinateManager:
    """The sites of one batch at every stride, and a cache of the kernel maps between them.

    Every sparse tensor derived from one input shares its manager, so a network builds each
    coordinate set and each kernel map once per forward, and a transposed conv finds the
    finer sites (and the map) its down-sampling counterpart used.
    """

    def __init__(self, points: Tensor, batch_size: int):
        """``points``: int (P, 4) rows [b, x, y, z] at stride 1, duplicates allowed.

        The sites at stride 1 are the distinct points in key order; ``point_rows`` (P,) is
        the site row of each point.
        """
        points = points.to(torch.int64)
        self.batch_size = int(batch_size)
        self.device = points.device
        if len(points):
            lo = points[:, 1:].min(0).values
            hi = points[:, 1:].max(0).values
        else:
            lo = hi = torch.zeros(3, dtype=torch.int64, device=points.device)
        self.lo = lo - PAD
        self.radix = [int(v) for v in (hi - lo + 2 * PAD + 1).tolist()]
        span = max(self.batch_size, 1)
        for r in self.radix:
            span *= r
        if span >= 2**62:
            raise ValueError(f"sparse batch too large for int64 keys (extent radix {self.radix})")
        self._weights = torch.tensor([self.radix[0] * self.radix[1] * self.radix[2],
                                      self.radix[1] * self.radix[2], self.radix[2], 1],
                                     dtype=torch.int64, device=points.device)
        keys, self.point_rows = torch.unique(self.key(points), return_inverse=True)
        self._keys: dict[int, Tensor] = {1: keys}
        self._coords: dict[int, Tensor] = {1: self._decode(keys)}
        self._maps: dict[tuple, KernelMap] = {}

    # --- keys -------------------------------------------------------------------------------
    def key(self, coords: Tensor) -> Tensor:
        return coords[:, 0] * self._weights[0] + ((coords[:, 1:] - self.lo) * self._weights[1:]).sum(1)

    def offset_keys(self, offsets: Tensor) -> Tensor:
        """Key increments of spatial offsets (K, 3)."""
        return (offsets * self._weights[1:]).sum(1)

    # --- coordinates ------------------------------------------------------------------------
    def strides(self) -> list[int]:
        return sorted(self._coords)

    def coords(self, stride: int) -> Tensor:
        if stride not in self._coords:
            raise KeyError(f"no sites at stride {stride}; known strides {self.strides()}")
        return self._coords[stride]

    def keys(self, stride: int) -> Tensor:
        return self._keys[stride]

    def downsample(self, stride: int, out_stride: int) -> Tensor:
        """Sites at ``out_stride`` quantised from those at ``stride`` (created on first use)."""
        if out_stride not in self._coords:
            if out_stride % stride:
                raise ValueError(f"stride {out_stride} is not a multiple of {stride}")
            c = self._coords[stride]
            q = torch.cat([c[:, :1], torch.div(c[:, 1:], out_stride, rounding_mode="floor") * out_stride], 1)
            keys = torch.unique(self.key(q))  # sorted, so sites stay in key order
            self._keys[out_stride] = keys
            self._coords[out_stride] = self._decode(keys)
        return self._coords[out_stride]

    def _decode(self, keys: Tensor) -> Tensor:
        rx, ry, rz = self.radix
        z = keys % rz
        rest = torch.div(keys, rz, rounding_mode="floor")
        y = rest % ry
        rest = torch.div(rest, ry, rounding_mode="floor")
        x = rest % rx
        b = torch.div(rest, rx, rounding_mode="floor")
        return torch.stack([b, x + self.lo[0], y + self.lo[1], z + self.lo[2]], 1)

    # --- kernel maps ------------------------------------------------------------------------
    def kernel_map(self, in_stride: int, out_stride: int, kernel_size: int, dilation: int = 1) -> KernelMap:
        """Pairs for a conv from ``in_stride`` to ``out_stride`` (equal: submanifold).

        Output site ``u`` reads input site ``u + offset * in_stride * dilation`` for each
        kernel offset; inputs no output reaches are dropped, as in MinkowskiEngine.
        """
        cache_key = (in_stride, out_stride, kernel_size, dilation)
        kmap = self._maps.get(cache_key)
        if kmap is None:
            kmap = self._build(in_stride, out_stride, kernel_size, dilation)
            self._maps[cache_key] = kmap
        return kmap

    def _build(self, in_stride: int, out_stride: int, kernel_size: int, dilation: int) -> KernelMap:
        offsets = kernel_offsets(kernel_size, self.device) * (in_stride * dilation)
        reach = int(offsets.abs().max()) + out_stride
        if reach >= PAD:
            raise ValueError(f"kernel reach {reach} voxels exceeds the key padding {PAD}")
        self.downsample(in_stride, out_stride)
        keys_in, keys_out = self._keys[in_stride], self._keys[out_stride]
        deltas = self.offset_keys(offsets)
        n_in, n_out, vol = len(keys_in), len(keys_out), len(deltas)
        submanifold = in_stride == out_stride and kernel_size % 2 == 1
        centre = vol // 2 if submanifold else None
        # A submanifold map is symmetric: offset K-1-i holds offset i's pairs reversed, so
        # only the first half is searched.
        todo = list(range(centre)) if submanifold else list(range(vol))
        found: dict[int, tuple[Tensor, Tensor]] = {}
        block = max(1, _QUERY_BLOCK // max(n_out, 1))
        ar = torch.arange(n_out, device=self.device)
        for start in range(0, len(todo), block):
            ks = todo[start:start + block]
            q = keys_out[None, :] + deltas[ks, None]
            pos = torch.searchsorted(keys_in, q).clamp_(max=max(n_in - 1, 0))
            hit = keys_in[pos] == q if n_in else torch.zeros_like(q, dtype=torch.bool)
            per_k = hit.sum(1).tolist()
            ins = torch.split(pos[hit], per_k)
            rows = ar.expand(len(ks), n_out)[hit]
            outs = torch.split(rows, per_k)
            for j, k in enumerate(ks):
                found[k] = (ins[j], outs[j])
        if submanifold:
            found[centre] = (ar, ar)
            for k in range(centre):
                i, o = found[k]
                found[vol - 1 - k] = (o, i)
        parts = [found[k] for k in range(vol)]
        return KernelMap(in_idx=torch.cat([p[0] for p in parts]), out_idx=torch.cat([p[1] for p in parts]),
                         counts=[len(p[0]) for p in parts], n_in=n_in, n_out=n_out, identity=centre)

    def transposed_map(self, coarse_stride: int, fine_stride: int, kernel_size: int) -> KernelMap:
        """Pairs for a transposed conv from ``coarse_stride`` back onto ``fine_stride``."""
        if fine_stride not in self._coords:
            raise KeyError(f"transposed conv needs the sites at stride {fine_stride}; "
                           f"known strides {self.strides()}")
        return self.kernel_map(fine_stride, coarse_stride, kernel_size).transposed()

"""Coordinates of a sparse batch and the kernel maps between them.

Coordinates are int64 rows ``[b, x, y, z]`` in units of the finest voxel; at tensor stride
``s`` the spatial part is a multiple of ``s`` (MinkowskiEngine's convention), so a strided
conv from stride ``t`` to ``s * t`` maps every site to ``floor(x / (s t)) * (s t)``.

Sites are identified by one int64 key, a mixed-radix code of (b, x, y, z) whose radix leaves
``PAD`` empty voxels around the batch's bounding box: shifting a site by a kernel offset is
one addition in key space and can never wrap into another row, column or sample. The sites
of each stride are kept sorted by key.

Kernel maps are built in two ways, both without a hash table or a loop over sites:

- search: ``searchsorted`` of the shifted keys of every output in the sorted input keys. Used
  for small sets, for 5x5x5 or dilated submanifold kernels and for strided kernels reaching
  further than the neighbouring coarse sites.
- hierarchy: the 3x3x3 neighbours of a site lie in the 2x2x2 blocks (parents) next to its
  own block, so a site's neighbour table is two gathers through the parent's neighbour table
  and the parents' children tables; likewise every strided map with a kernel reaching at most
  one coarse site away (k2 s2, k3 s2, k5 s2, k3 s3, k1 s2). Tables are built coarse to fine,
  recursively, and the search runs only on the coarsest, smallest set.
"""
from __future__ import annotations

import itertools
from collections.abc import Callable
from dataclasses import dataclass

import torch
from torch import Tensor

# Strides and searched kernel reaches must stay below this many voxels (ResNet14's conv5, k3
# s3 at stride 64, reaches 256); radix**3 * batch stays far below 2**63 for room-sized scenes.
PAD = 2048
# Sets up to this size get their neighbour table by search; larger ones from their parents.
SEARCH_BELOW = 4096
# Bound on the (offsets x sites) query block searched at once, to cap memory.
_QUERY_BLOCK = 1 << 23
# Tables hold int32 rows: half the memory traffic of int64 in their big gathers. Flat
# indices into (27, N + 1) tables limit a batch to ~79 M sites per stride.
_TABLE = torch.int32
_MAX_SITES = (2**31 - 1) // 27 - 1


def kernel_offsets(kernel_size: int, device=None) -> Tensor:
    """int64 (k**3, 3) offsets in units of the input stride, ordered like conv3d weights.

    Odd kernels are centred (-(k // 2) .. k // 2); even kernels start at the output site
    (0 .. k - 1), so that a k = 2, stride 2 kernel covers exactly one 2x2x2 block.
    """
    lo = -(kernel_size // 2) if kernel_size % 2 else 0
    r = range(lo, lo + kernel_size)
    return torch.tensor(list(itertools.product(r, r, r)), dtype=torch.int64, device=device).view(-1, 3)


def _flat(cube: Tensor, side: int) -> Tensor:
    """Index of (..., 3) cells of a side**3 cube in kernel_offsets order (cells 0..side-1)."""
    return (cube[..., 0] * side + cube[..., 1]) * side + cube[..., 2]


@dataclass
class Blocks:
    """A strided map as blocks: output ``u`` reads, for each used jump ``j``, the s x s x s
    block of input cells of the coarse site ``rows[u, j]``; kernel offset ``d`` is entry
    ``weight_rows[d]`` of the flattened (jump, cell) grid."""

    children: Tensor  # int32 (s**3, N_out + 1): input row per cell, n_in where empty
    rows: Tensor  # int32 (N_out, J): coarse neighbour per used jump, N_out where missing
    weight_rows: Tensor  # int64 (K,): each offset's row in the (J * s**3) block layout


class KernelMap:
    """Which input row each output row reads at each kernel offset.

    Two views of the same map, each made on first use (from the other, or from a builder):
    - pairs (``in_idx``, ``out_idx``, int64), concatenated offset after offset with ``counts``
      per offset (the per-offset convolution);
    - ``table``, (K, N_out), the input row or ``n_in`` where there is none (im2col).
    A strided map built through the coarse blocks also has ``blocks`` (:class:`Blocks`): the
    same map as whole 2x2x2 (or 3x3x3) blocks of inputs, for the single-channel stem.
    Within one offset every input and every output row occurs at most once. ``identity``
    marks the offset whose pairs are (i, i) for all rows (the centre of a submanifold
    kernel), which the convolution applies as a plain matmul.
    """

    def __init__(self, n_in: int, n_out: int, volume: int, identity: int | None = None, *,
                 table: Tensor | Callable[[], Tensor] | None = None, in_idx: Tensor | None = None,
                 out_idx: Tensor | None = None, counts: list[int] | None = None, blocks: Blocks | None = None):
        if table is None and in_idx is None:
            raise ValueError("a kernel map needs a table or pairs")
        self.n_in, self.n_out, self.volume, self.identity = n_in, n_out, volume, identity
        self._build_table = table if callable(table) else None
        self._table = None if callable(table) else table
        self._in, self._out, self._counts = in_idx, out_idx, counts
        self.blocks = blocks
        self._split = None
        self.cache: dict = {}  # derived formats (transposed map, backends)

    def __repr__(self) -> str:
        return f"KernelMap(n_in={self.n_in}, n_out={self.n_out}, volume={self.volume})"

    def _from_table(self) -> None:
        table = self.table.view(-1)
        flat = (table < self.n_in).nonzero().squeeze(1)  # grouped by offset
        k = torch.div(flat, max(self.n_out, 1), rounding_mode="floor")
        self._in = table.index_select(0, flat).long()
        self._out = flat - k * self.n_out
        self._counts = torch.bincount(k, minlength=self.volume).tolist()

    @property
    def in_idx(self) -> Tensor:
        if self._in is None:
            self._from_table()
        return self._in

    @property
    def out_idx(self) -> Tensor:
        if self._out is None:
            self._from_table()
        return self._out

    @property
    def counts(self) -> list[int]:
        if self._counts is None:
            self._from_table()
        return self._counts

    @property
    def table(self) -> Tensor:
        if self._table is None and self._build_table is not None:
            self._table, self._build_table = self._build_table(), None
        elif self._table is None:
            dev = self._in.device
            k_of = torch.repeat_interleave(torch.arange(self.volume, device=dev), torch.tensor(self._counts, device=dev))
            table = torch.full((self.volume, self.n_out), self.n_in, dtype=_TABLE, device=dev)
            table.view(-1)[k_of * self.n_out + self._out] = self._in.to(_TABLE)
            self._table = table
        return self._table

    def pairs(self) -> tuple[tuple[Tensor, ...], tuple[Tensor, ...]]:
        """(input rows per offset, output rows per offset), views into in_idx / out_idx."""
        if self._split is None:
            self._split = (torch.split(self.in_idx, self.counts), torch.split(self.out_idx, self.counts))
        return self._split

    def transposed(self) -> KernelMap:
        """The same pairs read backwards: a transposed conv onto the input's sites."""
        if "transposed" not in self.cache:
            self.cache["transposed"] = KernelMap(self.n_out, self.n_in, self.volume, self.identity,
                                                 in_idx=self.out_idx, out_idx=self.in_idx, counts=self.counts)
        return self.cache["transposed"]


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
        if len(keys) > _MAX_SITES:
            raise ValueError(f"{len(keys)} sites exceed the {_MAX_SITES} the int32 tables can index")
        self._keys: dict[int, Tensor] = {1: keys}
        self._coords: dict[int, Tensor] = {1: self._decode(keys)}
        self._maps: dict[tuple, KernelMap] = {}
        self._tables: dict[tuple, Tensor] = {}  # parents, children and neighbour tables

    # --- keys -------------------------------------------------------------------------------
    def key(self, coords: Tensor) -> Tensor:
        return coords[:, 0] * self._weights[0] + ((coords[:, 1:] - self.lo) * self._weights[1:]).sum(1)

    def offset_keys(self, offsets: Tensor) -> Tensor:
        """Key increments of spatial offsets (K, 3)."""
        return (offsets * self._weights[1:]).sum(1)

    def _decode(self, keys: Tensor) -> Tensor:
        rx, ry, rz = self.radix
        z = keys % rz
        rest = torch.div(keys, rz, rounding_mode="floor")
        y = rest % ry
        rest = torch.div(rest, ry, rounding_mode="floor")
        x = rest % rx
        b = torch.div(rest, rx, rounding_mode="floor")
        return torch.stack([b, x + self.lo[0], y + self.lo[1], z + self.lo[2]], 1)

    # --- coordinates ------------------------------------------------------------------------
    def strides(self) -> list[int]:
        return sorted(self._coords)

    def coords(self, stride: int) -> Tensor:
        if stride not in self._coords:
            raise KeyError(f"no sites at stride {stride}; known strides {self.strides()}")
        return self._coords[stride]

    def keys(self, stride: int) -> Tensor:
        return self._keys[stride]

    def size(self, stride: int) -> int:
        return len(self._keys[stride])

    def downsample(self, stride: int, out_stride: int) -> Tensor:
        """Sites at ``out_stride`` quantised from those at ``stride`` (created on first use)."""
        self.parents(stride, out_stride)
        return self._coords[out_stride]

    def parents(self, stride: int, out_stride: int) -> Tensor:
        """int64 (N_stride,): the row at ``out_stride`` of each site's quantised site."""
        key = ("parents", stride, out_stride)
        if key not in self._tables:
            if out_stride % stride:
                raise ValueError(f"stride {out_stride} is not a multiple of {stride}")
            if out_stride >= PAD:  # quantised sites must stay inside the key padding
                raise ValueError(f"stride {out_stride} exceeds the key padding {PAD}")
            c = self.coords(stride)
            q = self.key(torch.cat([c[:, :1], torch.div(c[:, 1:], out_stride, rounding_mode="floor") * out_stride], 1))
            if out_stride in self._keys:  # made from another stride: same sites, find the rows
                parent = torch.searchsorted(self._keys[out_stride], q)
            else:
                keys, parent = torch.unique(q, return_inverse=True)  # sorted: sites stay in key order
                self._keys[out_stride] = keys
                self._coords[out_stride] = self._decode(keys)
            self._tables[key] = parent
        return self._tables[key]

    def slots(self, stride: int, out_stride: int) -> Tensor:
        """int64 (N_stride,): each site's cell in its parent's s x s x s block, s = out_stride / stride."""
        key = ("slots", stride, out_stride)
        if key not in self._tables:
            parent = self.parents(stride, out_stride)
            rel = torch.div(self._coords[stride][:, 1:] - self._coords[out_stride][parent, 1:], stride,
                            rounding_mode="floor")
            self._tables[key] = _flat(rel, out_stride // stride)
        return self._tables[key]

    def children(self, stride: int, out_stride: int) -> Tensor:
        """int32 (s**3, N_out + 1): the row at ``stride`` in each cell of each coarse site's
        block, N_stride where the cell is empty; the last column (a missing coarse site) is empty."""
        key = ("children", stride, out_stride)
        if key not in self._tables:
            parent, slot = self.parents(stride, out_stride), self.slots(stride, out_stride)
            n, width = len(parent), self.size(out_stride) + 1
            table = torch.full(((out_stride // stride) ** 3, width), n, dtype=_TABLE, device=self.device)
            table.view(-1)[slot * width + parent] = torch.arange(n, dtype=_TABLE, device=self.device)
            self._tables[key] = table
        return self._tables[key]

    def neighbours(self, stride: int) -> Tensor:
        """int32 (27, N): row of each site's 3x3x3 neighbour at each offset, N where the voxel
        is empty. Built from the parents' table."""
        key = ("neighbours", stride)
        if key not in self._tables:
            n = self.size(stride)
            coarse = 2 * stride
            # Coarsening stops paying once it no longer shrinks the set (one site per sample).
            if n <= SEARCH_BELOW or len(self.downsample(stride, coarse)) >= n:
                table = self._search_table(stride, stride, kernel_offsets(3, self.device))
            else:
                table = self._through_parents(stride, coarse, kernel_offsets(3, self.device), fine_query=True)
            self._tables[key] = table
        return self._tables[key]

    # --- kernel maps ------------------------------------------------------------------------
    def kernel_map(self, in_stride: int, out_stride: int, kernel_size: int, dilation: int = 1) -> KernelMap:
        """Pairs for a conv from ``in_stride`` to ``out_stride`` (equal: submanifold).

        Output site ``u`` reads input site ``u + offset * in_stride * dilation`` for each
        kernel offset; inputs no output reaches are dropped, as in MinkowskiEngine.
        """
        cache_key = (in_stride, out_stride, kernel_size, dilation)
        kmap = self._maps.get(cache_key)
        if kmap is None:
            self.coords(in_stride)  # a clear error for a stride no layer has produced
            kmap = self._build(in_stride, out_stride, kernel_size, dilation)
            self._maps[cache_key] = kmap
        return kmap

    def _build(self, in_stride: int, out_stride: int, kernel_size: int, dilation: int) -> KernelMap:
        offsets = kernel_offsets(kernel_size, self.device) * dilation
        n_in = self.size(in_stride)
        if in_stride == out_stride:
            centre = len(offsets) // 2
            if kernel_size == 3 and dilation == 1:
                table = self.neighbours(in_stride)
            else:
                table = self._search_table(in_stride, in_stride, offsets)
            return KernelMap(n_in, n_in, len(offsets), centre, table=table)
        self.downsample(in_stride, out_stride)
        n_out = self.size(out_stride)
        s = out_stride // in_stride
        jump = torch.div(offsets, s, rounding_mode="floor")
        if int(jump.abs().max()) > 1:
            return KernelMap(n_in, n_out, len(offsets), table=self._search_table(in_stride, out_stride, offsets))
        jumps = _flat(jump + 1, 3)
        used, pos = torch.unique(jumps, return_inverse=True)
        if bool((jump == 0).all()):  # the kernel stays inside each block (k <= s): the site's own
            rows = torch.arange(n_out, dtype=_TABLE, device=self.device)[:, None]
        else:
            rows = self.neighbours(out_stride).index_select(0, used).T.contiguous()
        blocks = Blocks(self.children(in_stride, out_stride), rows, pos * s**3 + _flat(offsets - s * jump, s))
        return KernelMap(n_in, n_out, len(offsets), blocks=blocks,
                         table=lambda: self._through_parents(in_stride, out_stride, offsets))

    def _search_table(self, in_stride: int, out_stride: int, offsets: Tensor) -> Tensor:
        """(K, N_out) table by searchsorted of each output's shifted keys in the input keys."""
        reach = int(offsets.abs().max()) * in_stride + out_stride
        if reach >= PAD:
            raise ValueError(f"kernel reach {reach} voxels exceeds the key padding {PAD}")
        keys_in, keys_out = self._keys[in_stride], self._keys[out_stride]
        n_in, n_out = len(keys_in), len(keys_out)
        deltas = self.offset_keys(offsets * in_stride)
        table = torch.full((len(deltas), n_out), n_in, dtype=_TABLE, device=self.device)
        if n_in == 0:
            return table
        block = max(1, _QUERY_BLOCK // max(n_out, 1))
        for start in range(0, len(deltas), block):
            q = keys_out[None, :] + deltas[start:start + block, None]  # rows sorted: cache-friendly search
            pos = torch.searchsorted(keys_in, q).clamp_(max=n_in - 1)
            table[start:start + block] = torch.where(keys_in[pos] == q, pos, n_in)
        return table

    def _through_parents(self, stride: int, coarse_stride: int, offsets: Tensor, fine_query: bool = False) -> Tensor:
        """(K, N_query) table of the sites at ``stride`` at each offset, via the coarse blocks.

        With ``fine_query`` the query sites are those at ``stride`` themselves (a submanifold
        table), otherwise the coarse sites (a strided map to ``coarse_stride``). A query in
        cell ``e`` of its block (0 for a coarse site) looking at offset ``d`` lands in cell
        ``(e + d) mod s`` of the block ``floor((e + d) / s)`` blocks away, which must be a
        3x3x3 neighbour of its own block. Two flat gathers per entry, nothing searched.
        """
        s = coarse_stride // stride
        children = self.children(stride, coarse_stride)
        width = children.shape[1]  # coarse sites + 1
        if fine_query:
            block, cell = self.parents(stride, coarse_stride).to(_TABLE), self.slots(stride, coarse_stride)
            r = torch.arange(s, device=self.device)
            cells = torch.stack(torch.meshgrid(r, r, r, indexing="ij"), -1).view(1, -1, 3)  # every cell
        else:  # every query is a coarse site, in cell 0 of its own block
            block = torch.arange(width - 1, dtype=_TABLE, device=self.device)
            cell = None
            cells = torch.zeros(1, 1, 3, dtype=torch.int64, device=self.device)
        target = offsets[:, None] + cells  # (K, cells, 3)
        jump = torch.div(target, s, rounding_mode="floor")

        def per_query(lut: Tensor) -> Tensor:
            """A small (K, cells) table read at each query's cell: (K, N) or, one cell, (K, 1)."""
            lut = lut.to(_TABLE)
            return lut if cell is None else torch.gather(lut, 1, cell[None].expand(len(lut), -1))

        cell_base = per_query(_flat(target - s * jump, s) * width)
        if bool((jump == 0).all()):  # the kernel stays inside each block: children alone
            nb_block = block[None, :]
        else:  # blocks are sites, so the neighbour table needs no column for a missing one
            nbrs = self.neighbours(coarse_stride)
            index = per_query(_flat(jump + 1, 3) * nbrs.shape[1]) + block[None, :]
            nb_block = nbrs.view(-1).index_select(0, index.view(-1)).view(index.shape)
        # A missing block (index width - 1) reads the empty last column of the children table.
        index = cell_base + nb_block
        return children.view(-1).index_select(0, index.view(-1)).view(index.shape)

    def transposed_map(self, coarse_stride: int, fine_stride: int, kernel_size: int) -> KernelMap:
        """Pairs for a transposed conv from ``coarse_stride`` back onto ``fine_stride``."""
        if fine_stride not in self._coords:
            raise KeyError(f"transposed conv needs the sites at stride {fine_stride}; "
                           f"known strides {self.strides()}")
        return self.kernel_map(fine_stride, coarse_stride, kernel_size).transposed()

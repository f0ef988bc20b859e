"""Procedural indoor scans in ScanNet's on-disk format: the suite's embedded default dataset.

``generate(out, n)`` writes ``out/scans/scene%04d_%02d/`` folders (``.txt``, ``_vh_clean_2.ply``,
``_vh_clean_2.labels.ply``) that :func:`datamodules.scannet.read_scan` reads like real ScanNet.

The model
---------
*Dataset.* Scans are allocated to the 21 ScanNet scene types by ScanNet's imbalanced
frequencies (many bedrooms, offices, bathrooms and living rooms, few gyms and game rooms) after
a floor per type: 2 scans each from 42 scans on, 1 % of the set each from 200 on, so that any
set of 42 or more contains every type twice. A type's scans are grouped into *spaces* of 1-3
scans (about 2 on average, as ScanNet's 1513 scans of 707 spaces); a type with two scans or
more has two spaces or more, so a room-disjoint split can put it on both sides. Space order
is shuffled; ``scene%04d_%02d`` is space, re-scan.

*Space* (random stream seeded by (seed, space)). A recipe per type (``scenes.py``) draws a
floor plan, rectangular or L-shaped, of type-specific size and height (narrow, long or
L-shaped hallways; small bathrooms, closets and copy rooms; large libraries, classrooms,
lobbies and gyms; tall stairwells with one or two flights), doors, windows with curtains or
blinds, and furniture from shared building blocks: a desk with its chair, a table with chairs
around it, a seating group, a bed with nightstands, a counter run with sink, hob and wall
cabinets, shelves, cabinets, appliances, wall hangings and floor clutter. Types differ in
which blocks occur, how often, how many and how they are arranged (chairs in rows facing a
whiteboard, around one long table, at desks along the walls or in back-to-back clusters;
shelves in parallel rows or along the walls), and some are confusable on purpose: an apartment
is two or three zones (bedroom, living room, kitchen, dining, bath parts), sometimes behind
partial interior walls; a lounge is a large living room with several seating groups, like a
lobby; misc is a random mix of blocks, or a badly covered scan of any other type; beds,
tables, sinks, refrigerators and shelves all occur in several types. Objects are boxes,
cylinder mantles and disks with NYU40 labels: the 20 benchmark classes plus ignored ones
(ceiling, pillow, clothes, box, books, television, otherstructure, otherprop, ...).

*Scan* (random stream seeded by (seed, space, re-scan)). A visit moves the chairs, opens or
closes doors, draws the shower curtain differently and finds some clutter gone. The sensor
samples points on the surfaces (multinomial over area, with a per-surface effort), removes
what it cannot see or did not cover (openings, floor and walls behind solid furniture, most of
the ceiling, wall tops above a per-wall height, missing wall stretches, round holes, an
unscanned part of the room, a smooth density field), leaves some objects and patches
unannotated (NYU40 0), adds depth noise with a heavy tail and stray points, and colours the
points: per-class palettes with per-object variation, shading under the room's light, uneven
illumination, exposure and white balance. Wall and floor colours are drawn per space, most of
the time from the finishes of the room's function and otherwise from generic palettes
(``furniture.FINISHES``: tiled bathrooms and kitchens, carpeted offices and conference rooms,
wooden floors at home, wood-panelled and dark-floored libraries, painted classrooms on lino,
rubber gym floors, stone lobbies, concrete storage); the finishes share colours across types,
so colour is evidence for a type, never proof. About 10k-150k points
per scan at ``scale`` 1 (more surface, more points; 68k on average); ``scale`` multiplies the
count and changes nothing else about the scan. Points are written in a frame turned by a
random yaw and shifted; the ``axisAlignment`` line maps them back to the aligned room (floor
at z = 0, walls parallel to x and y, plan inside [0, W] x [0, D]).

Same seed, same bytes: every random draw comes from a stream seeded by (seed, space[, scan]),
so the output does not depend on ``workers``.

*Held-out test rooms.* ``generate(..., first_space=TEST_FIRST_SPACE)`` draws another set of
scans from the same code and settings: its own plan stream, spaces numbered from 5000 (ids
``scene5000_00`` on), so every test scan is a new room that no training or validation scan
shares, with the same distributions.
"""
from __future__ import annotations

import multiprocessing as mp
import os
import shutil
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..scannet import NUM_SCENE_TYPES, SCENE_TYPES, Scan, nyu40_to_train, write_scan
from .scenes import FREQUENCY, build
from .sensor import capture

# Bumped whenever the same (seed, scans, scale) would give other scans, so that a dataset written
# by an older generator is rewritten (benchmark.store.dataset compares it with the .complete marker).
GENERATOR_VERSION = 2  # 2: finishes by room function
SPACE_SIZES = (1, 2, 3)
SPACE_SIZE_P = (0.3, 0.45, 0.25)
TEST_FIRST_SPACE = 5000  # the held-out test rooms' space ids start here (benchmark.store.dataset)


@dataclass(frozen=True)
class ScanSpec:
    scene_id: str
    space: int
    rescan: int
    scene_type: int  # ScanNet id 1..21


@dataclass
class SyntheticScan:
    scan: Scan  # raw (unaligned) coordinates, as written
    meta: dict[str, str]
    labels_nyu40: np.ndarray  # uint16 (N,)
    aligned: np.ndarray  # float64 (N, 3): the same points in the aligned room frame
    room: tuple[float, float, float]  # W, D, H: the aligned plan lies in [0, W] x [0, D], floor at z = 0
    floor_area: float  # m^2 (less than W * D for an L-shaped plan)


def allocate(num_scans: int) -> dict[int, int]:
    """Scans per scene type: a floor for every type, the rest by ScanNet's frequencies."""
    floor = max(min(2, num_scans // NUM_SCENE_TYPES), num_scans // 100)
    counts = {t: floor for t in range(1, NUM_SCENE_TYPES + 1)}
    rest = num_scans - floor * NUM_SCENE_TYPES
    w = np.array([FREQUENCY[t] for t in counts], float)
    quota = rest * w / w.sum()
    extra = np.floor(quota).astype(int)
    order = np.argsort(-(quota - extra), kind="stable")  # largest remainders, ties by type id
    extra[order[: rest - extra.sum()]] += 1
    return {t: counts[t] + int(e) for t, e in zip(counts, extra)}


def plan(num_scans: int, seed: int = 0, first_space: int = 0) -> list[ScanSpec]:
    """Which scan is which: scene ids, their spaces and scene types (sorted by scene id).

    ``first_space`` > 0: another draw (its own stream) whose spaces are numbered from there."""
    rng = np.random.default_rng([seed, 0x5CA1] if first_space == 0 else [seed, 0x5CA1, first_space])
    spaces: list[tuple[int, int]] = []  # (scene type, number of scans)
    for t, count in allocate(num_scans).items():
        left = count
        while left > 0:
            k = min(int(rng.choice(SPACE_SIZES, p=SPACE_SIZE_P)), left)
            if k == count and count >= 2:  # keep two spaces at least, for room-disjoint splits
                k = count - 1
            spaces.append((t, k))
            left -= k
    if first_space + len(spaces) > 10_000:
        raise ValueError(f"{num_scans} scans from space {first_space} on do not fit ScanNet's 4-digit scene ids")
    specs = []
    for space, i in enumerate(rng.permutation(len(spaces)), start=first_space):
        t, k = spaces[i]
        specs += [ScanSpec(f"scene{space:04d}_{r:02d}", space, r, t) for r in range(k)]
    return specs


def make_scan(spec: ScanSpec, seed: int = 0, scale: float = 1.0) -> SyntheticScan:
    """Build one scan in memory (deterministic in seed, space and re-scan index)."""
    space_rng = np.random.default_rng([seed, spec.space, 0])
    scan_rng = np.random.default_rng([seed, spec.space, spec.rescan + 1])
    ctx = build(spec.scene_type, space_rng, scan_rng)
    cap = capture(ctx, scan_rng, scale)
    raw = cap.xyz @ cap.pose[:3, :3].T + cap.pose[:3, 3]
    align = np.linalg.inv(cap.pose)
    align[3] = (0, 0, 0, 1)
    meta = {
        "axisAlignment": " ".join(repr(float(v)) for v in align.ravel()),
        "colorHeight": "968", "colorWidth": "1296", "depthHeight": "480", "depthWidth": "640",
        "fx_color": "1170.187988", "fx_depth": "571.623718", "fy_color": "1170.187988",
        "fy_depth": "571.623718", "mx_color": "647.75", "mx_depth": "319.5", "my_color": "483.75",
        "my_depth": "239.5",
        "numColorFrames": str(int(scan_rng.integers(800, 6000))),
        "sceneType": SCENE_TYPES[spec.scene_type - 1],
    }
    meta["numDepthFrames"] = meta["numColorFrames"]
    scan = Scan(scene_id=spec.scene_id, xyz=raw.astype(np.float32), rgb=cap.rgb,
                sem=nyu40_to_train(cap.label), scene_type=spec.scene_type)
    room = (ctx.room.W, ctx.room.D, ctx.room.H)
    return SyntheticScan(scan=scan, meta=meta, labels_nyu40=cap.label, aligned=cap.xyz, room=room,
                         floor_area=ctx.room.area)


def write(spec: ScanSpec, root: Path, seed: int = 0, scale: float = 1.0) -> Path:
    """Write one scan folder under ``root`` (the ``scans/`` folder); a folder appears complete
    or not at all: files go to a hidden temporary folder that is renamed when done."""
    root = Path(root)
    made = make_scan(spec, seed, scale)
    final = root / spec.scene_id
    tmp = root / f".tmp-{spec.scene_id}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    # write_scan names the files after their folder, so write into tmp/<scene id>.
    write_scan(tmp / spec.scene_id, made.scan, made.meta, labels_nyu40=made.labels_nyu40)
    if final.exists():
        old = root / f".old-{spec.scene_id}-{os.getpid()}"
        final.rename(old)
        shutil.rmtree(old)
    (tmp / spec.scene_id).rename(final)
    tmp.rmdir()
    return final


def _write(job: tuple[ScanSpec, str, int, float]) -> str:
    spec, root, seed, scale = job
    write(spec, Path(root), seed, scale)
    return spec.scene_id


def generate(out: Path, num_scans: int, seed: int = 0, scale: float = 1.0, workers: int = 1,
             first_space: int = 0) -> list[str]:
    """Write ``num_scans`` scans to ``out/scans/``; return their scene ids (sorted).
    ``first_space``: see :func:`plan` (the held-out test rooms).

    Existing scans of the same ids are replaced; debris of a killed run is removed. With
    ``workers`` > 1 the scans are written by spawned processes (a calling script needs the
    usual ``if __name__ == "__main__":`` guard)."""
    if num_scans < 1:
        raise ValueError(f"num_scans must be positive, got {num_scans}")
    if scale <= 0:
        raise ValueError(f"scale must be positive, got {scale}")
    root = Path(out) / "scans"
    root.mkdir(parents=True, exist_ok=True)
    for stale in [*root.glob(".tmp-*"), *root.glob(".old-*")]:  # left by a killed run
        shutil.rmtree(stale, ignore_errors=True)
    specs = plan(num_scans, seed, first_space)
    jobs = [(s, str(root), seed, float(scale)) for s in specs]
    if workers > 1:
        # spawn: the caller may hold threads (torch) that fork would copy in a locked state
        with mp.get_context("spawn").Pool(workers) as pool:
            for _ in pool.imap_unordered(_write, jobs, chunksize=4):
                pass
    else:
        for job in jobs:
            _write(job)
    return [s.scene_id for s in specs]


def generate_test(out: Path, num_scans: int, seed: int = 0, scale: float = 1.0, workers: int = 1) -> list[str]:
    """The held-out test rooms: ``num_scans`` scans of new spaces (:data:`TEST_FIRST_SPACE` on) in
    ``out/scans/``, listed in ``out/test_scans.txt`` (datamodules.splits.TEST_LIST), which is
    written last: a list names only scans that are all there."""
    from ..prepare import write_text_atomic
    from ..splits import TEST_LIST

    (Path(out) / TEST_LIST).unlink(missing_ok=True)
    ids = generate(out, num_scans, seed, scale, workers, first_space=TEST_FIRST_SPACE)
    write_text_atomic(Path(out) / TEST_LIST, "".join(f"{sid}\n" for sid in ids))
    return ids


__all__ = ["TEST_FIRST_SPACE", "ScanSpec", "SyntheticScan", "allocate", "generate", "generate_test", "make_scan", "plan", "write"]

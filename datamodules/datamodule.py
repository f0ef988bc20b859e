"""ScanNetDataModule: split + cache -> seeded, augmented train / val / test loaders.

Every training draw is seeded by (seed, epoch, scene index) and every evaluation draw by (seed,
scene id), not by worker or process, so a run is reproducible whatever ``num_workers``, and a
resumed run sees exactly the data an uninterrupted one would have seen. The input itself is built
by :mod:`datamodules.preprocess`, the one path that ``classify`` takes too.
"""
from __future__ import annotations

import math
from pathlib import Path

import lightning as L
import numpy as np
import torch
from torch.utils.data import DataLoader, Dataset, Sampler

from datamodules.batch import PADDING_ID, collate
from datamodules.errors import DataError  # also imported from here by callers
from datamodules.preprocess import evaluation_rng, network_input, select_points
from datamodules.scannet import IGNORE
from datamodules.splits import make_split, shared_space_count
from datamodules.transforms import build_augmentation


def crop_corner(xyz: np.ndarray, ratio: float) -> np.ndarray:
    """Mask of an axis-aligned box spanning ``ratio`` of the xy extent, anchored at the min corner
    (docs/facts.md section 11: the crop study keeps full height)."""
    lo, hi = xyz[:, :2].min(0), xyz[:, :2].max(0)
    return ((xyz[:, :2] <= lo + ratio * (hi - lo)).all(1))


class EpochSampler(Sampler):
    """Yields (epoch, index, padding) triples; shuffles by (seed, epoch) and shards over DDP ranks.

    Every rank gets ``ceil(n / W)`` items, so every rank runs the same number of batches (unequal
    counts hang a DDP run at the first collective one rank never reaches): the epoch's order is
    padded to a multiple of W by repeating its start, as ``DistributedSampler`` does, and rank r
    takes the items r, r + W, ... A padding item (``padding`` True) trains like any other; in an
    evaluation the dataset blanks it (:data:`PADDING_ID`), so every scene still counts once.
    """

    def __init__(self, n: int, shuffle: bool, seed: int, rank: int | None = None, world: int | None = None):
        self.n, self.shuffle, self.seed, self.epoch = n, shuffle, seed, 0
        self.rank, self.world = rank, world  # None: from torch.distributed when it runs

    def set_epoch(self, epoch: int) -> None:  # Lightning calls this at the start of every epoch
        self.epoch = epoch

    def _shard(self) -> tuple[int, int]:
        if self.world is not None:
            return int(self.rank or 0), int(self.world)
        if torch.distributed.is_available() and torch.distributed.is_initialized():
            return torch.distributed.get_rank(), torch.distributed.get_world_size()
        return 0, 1

    def __iter__(self):
        order = np.arange(self.n)
        if self.shuffle:
            order = np.random.default_rng([self.seed, self.epoch]).permutation(self.n)
        rank, world = self._shard()
        padded = np.resize(order, len(self) * world)  # np.resize repeats the order from its start
        return iter([(self.epoch, int(padded[j]), j >= self.n) for j in range(rank, len(padded), world)])

    def __len__(self) -> int:
        return math.ceil(self.n / self._shard()[1])


class SceneDataset(Dataset):
    def __init__(self, scene_ids: list[str], cache_dir: Path, *, num_points: int | None,
                 voxel_size: float | None, use_color: bool, augment: dict | None, seed: int,
                 train: bool, crop_ratio: float = 1.0, remove_class: int | None = None):
        from datamodules.prepare import load_cached

        self.scene_ids, self.cache_dir = list(scene_ids), Path(cache_dir)
        self.num_points, self.voxel_size, self.use_color = num_points, voxel_size, use_color
        self.transform = build_augmentation(augment if train else None)
        self.seed, self.train = seed, train
        self.crop_ratio, self.remove_class = crop_ratio, remove_class
        self._load = load_cached
        # Point inputs only ever need a prefix of the cached FPS order: keep just that in memory.
        self._prefix: list[dict] | None = None
        if num_points is not None:
            self._prefix = [self._read(i, prefix_only=True) for i in range(len(self.scene_ids))]

    def _read(self, i: int, prefix_only: bool = False) -> dict:
        d = self._load(self.cache_dir / f"{self.scene_ids[i]}.npz")
        if prefix_only and len(d["fps"]) >= self.num_points:
            idx = d["fps"][: self.num_points]
            return {"xyz": d["xyz"][idx], "rgb": d["rgb"][idx], "sem": d["sem"][idx].astype(np.int64),
                    "scene_type": int(d["scene_type"])}
        return {"xyz": d["xyz"], "rgb": d["rgb"], "sem": d["sem"].astype(np.int64),
                "scene_type": int(d["scene_type"]), "fps": d["fps"]}

    def __len__(self) -> int:
        return len(self.scene_ids)

    def __getitem__(self, item) -> dict:
        epoch, i, padding = (*item, False)[:3] if isinstance(item, tuple) else (0, item, False)
        sid = self.scene_ids[i]
        # Evaluation draws depend on neither the epoch nor the scene's place in the split: the same
        # scene is the same input every time, and the same as `scenebench classify` builds.
        rng = np.random.default_rng([self.seed, epoch, i, 1]) if self.train else evaluation_rng(self.seed, sid)
        scene = self._prefix[i] if self._prefix is not None else self._read(i)
        scene = select_points(scene, self.num_points, rng)
        if not self.train:
            scene = self._evaluation_edits(scene)
        sample = network_input(scene, sid, voxel_size=self.voxel_size, use_color=self.use_color, rng=rng,
                               transform=self.transform if self.train else None)
        if padding and not self.train:  # a repeat that only evens out the DDP shards: no labels, no row
            sample.update(label=IGNORE, sem=np.full_like(sample["sem"], IGNORE), scene_id=PADDING_ID)
        return sample

    def _evaluation_edits(self, scene: dict) -> dict:
        """The crop and class-removal studies edit only the evaluation scenes."""
        mask = np.ones(len(scene["xyz"]), dtype=bool)
        if self.crop_ratio < 1.0:
            mask &= crop_corner(scene["xyz"], self.crop_ratio)
        if self.remove_class is not None:
            mask &= scene["sem"] != self.remove_class
        if mask.all():
            return scene
        if not mask.any():
            mask[0] = True
        return {**scene, **{k: scene[k][mask] for k in ("xyz", "rgb", "sem")}}


def _check_arguments(a: dict) -> None:
    """Every argument in its range, before anything runs (a bad one is one line, no MLflow run)."""
    from datamodules.scannet import NUM_SEMANTIC_CLASSES
    from datamodules.splits import SPLIT_NAMES

    def need(ok: bool, what: str) -> None:
        if not ok:
            raise DataError(f"data.{what} (got {a[what.split(' ')[0]]!r})")

    def count(key: str, low: int, optional: bool = False) -> None:
        v = a[key]
        need((optional and v is None) or (isinstance(v, int) and not isinstance(v, bool) and v >= low),
             f"{key} must be an integer >= {low}" + (" or null" if optional else ""))

    need(a["input"] in ("points", "voxels"), "input must be 'points' or 'voxels'")
    need(a["split"] in SPLIT_NAMES, f"split must be one of {', '.join(SPLIT_NAMES)}")
    count("batch_size", 1)
    count("num_workers", 0)
    count("prepare_workers", 1)
    count("num_points", 1, optional=True)
    count("voxel_num_points", 1, optional=True)
    need(a["voxel_size"] is None or (isinstance(a["voxel_size"], (int, float)) and a["voxel_size"] > 0),
         "voxel_size must be > 0 metres or null")
    need(a["input"] != "voxels" or a["voxel_size"] is not None, "voxel_size is needed for input: voxels")
    need(isinstance(a["val_fraction"], (int, float)) and 0 < a["val_fraction"] < 1, "val_fraction must be in (0, 1)")
    need(isinstance(a["crop_ratio"], (int, float)) and 0 < a["crop_ratio"] <= 1, "crop_ratio must be in (0, 1]")
    need(a["remove_class"] is None or a["remove_class"] in range(NUM_SEMANTIC_CLASSES),
         f"remove_class must be a semantic train id 0..{NUM_SEMANTIC_CLASSES - 1} or null")
    need(a["eval_split"] in ("train", "val", "test"), "eval_split must be train, val or test")
    need(a["test_list"] is None or isinstance(a["test_list"], str), "test_list must be a file, auto or null")
    try:
        build_augmentation(a["augment"])
    except (ValueError, TypeError) as e:
        raise DataError(f"data.augment: {e}") from None


class ScanNetDataModule(L.LightningDataModule):
    """ScanNet-format data (real or the embedded synthetic set) through the scenebench cache.

    Args:
        data_root: folder holding ``scans/`` (ScanNet layout).
        cache_dir: prepared cache; default ``<data_root>/cache``. Built by ``prepare_data`` when stale.
        split: ``rooms`` (room-disjoint, default), ``official`` or ``paper`` (leaks re-scans).
        input: ``points`` (point networks: ``num_points`` as a prefix of the cached FPS order, None
            = all points) or ``voxels`` (sparse networks: one random point per ``voxel_size`` voxel).
            A profile sets both sizes; the model's config picks the input.
        use_color: rgb features (rgb/255 - 0.5) beside xyz.
        batch_size: global batch; divided by the number of processes under DDP.
        augment: which augmentations and their arguments (see transforms.build_augmentation).
        crop_ratio, remove_class: evaluation-scene edits of the crop and class-removal studies.
        voxel_num_points: sparse input of the sparsity study: first this many FPS points, then
            voxelise (the paper: "for Resnet14 we first downsample, then voxelise"); None = all.
        test_list: labelled test scans held out of train and val (datamodules.splits): a file of
            scene ids, ``auto`` (the data root's ``test_scans.txt`` when it has one) or null (none:
            the test part is the unlabelled scans).
    """

    def __init__(self, data_root: str = "data/synthetic", cache_dir: str | None = None, split: str = "rooms",
                 val_fraction: float = 0.3, split_seed: int = 0, input: str = "points",
                 num_points: int | None = 4096,
                 voxel_size: float | None = None, use_color: bool = False, batch_size: int = 16,
                 num_workers: int = 0, augment: dict | None = None, seed: int = 0,
                 crop_ratio: float = 1.0, remove_class: int | None = None, prepare_workers: int = 2,
                 eval_split: str = "val", voxel_num_points: int | None = None, test_list: str | None = "auto"):
        super().__init__()
        _check_arguments(locals())
        self.save_hyperparameters()
        self.data_root = Path(data_root)
        self.cache_dir = Path(cache_dir) if cache_dir else self.data_root / "cache"
        self.splits: dict[str, list[str]] = {}
        self.leakage = 0
        self.prepared = False  # set once the cache is known to be current

    # --- set-up -----------------------------------------------------------------------------
    def prepare_data(self) -> None:
        from datamodules.prepare import prepare

        if self.prepared:
            return
        scans = self.data_root / "scans"
        if not scans.is_dir():
            raise DataError(f"{scans}: data root has no scans/ folder (run `make data` or set data.data_root)")
        report = prepare(scans, self.cache_dir, workers=self.hparams.prepare_workers, progress=False)
        for msg in report.failed.values():
            print(f"scenebench: skipped scan: {msg}")
        self.prepared = True

    def available(self) -> dict[str, int]:
        import json

        manifest = self.cache_dir / "manifest.json"
        if not manifest.is_file():
            raise DataError(f"{manifest}: no cache manifest (run `scenebench prepare` or `make data`)")
        try:
            scans = json.loads(manifest.read_text())["scans"]
        except (ValueError, KeyError) as e:
            raise DataError(f"{manifest}: unreadable manifest ({e})") from None
        odd = [sid for sid in scans if Path(sid).name != sid or sid.startswith(".")]
        if odd:  # ids become file names in the cache folder: never a path out of it
            raise DataError(f"{manifest}: invalid scan id {odd[0]!r} (rebuild the cache with `scenebench prepare`)")
        return {sid: int(s["scene_type"]) for sid, s in scans.items() if s.get("status") == "ok"}

    @property
    def test_list_path(self) -> Path | None:
        """The labelled test list this data module holds out, if any."""
        from datamodules.splits import root_test_list

        if self.hparams.test_list == "auto":
            return root_test_list(self.data_root)
        return Path(self.hparams.test_list) if self.hparams.test_list else None

    @property
    def labelled_test(self) -> bool:
        """Whether the test part has labels: runs are then scored on it (benchmark.train.lightning_cli)."""
        return self.test_list_path is not None

    def _test_ids(self, available: dict[str, int]) -> list[str] | None:
        from datamodules.splits import SplitError, read_list

        path = self.test_list_path
        if path is None:
            return None
        try:
            ids = read_list(path)
        except SplitError as e:
            raise DataError(str(e)) from None
        missing = [sid for sid in ids if sid not in available]
        if missing:
            raise DataError(f"{path}: {len(missing)} test scans are not in {self.cache_dir} (first: {missing[0]})")
        unlabelled = [sid for sid in ids if not available[sid]]
        if unlabelled:
            raise DataError(f"{path}: {len(unlabelled)} test scans have no scene type (first: {unlabelled[0]})")
        return ids

    def setup(self, stage: str | None = None) -> None:
        if self.splits:
            return
        hp = self.hparams
        available = self.available()
        self.splits = make_split(hp.split, available, seed=hp.split_seed, val_fraction=hp.val_fraction,
                                 test_ids=self._test_ids(available))
        self.leakage = shared_space_count(self.splits["train"], self.splits["val"])

    def _dataset(self, part: str, train: bool) -> SceneDataset:
        hp = self.hparams
        ids = self.splits[part]
        if not ids:
            raise DataError(f"split {hp.split}/{part} is empty for {self.cache_dir}")
        voxels = hp.input == "voxels"
        return SceneDataset(ids, self.cache_dir, num_points=hp.voxel_num_points if voxels else hp.num_points,
                            voxel_size=hp.voxel_size if voxels else None,
                            use_color=hp.use_color, augment=hp.augment, seed=hp.seed, train=train,
                            crop_ratio=1.0 if train else hp.crop_ratio,
                            remove_class=None if train else hp.remove_class)

    def _per_process_batch(self) -> int:
        world = self.trainer.world_size if self.trainer is not None else 1
        return max(1, math.ceil(self.hparams.batch_size / world))

    def _loader(self, part: str, train: bool) -> DataLoader:
        ds = self._dataset(part, train)
        return DataLoader(ds, batch_size=self._per_process_batch(), sampler=EpochSampler(len(ds), train,
                          self.hparams.seed), collate_fn=collate, num_workers=self.hparams.num_workers,
                          drop_last=train and len(ds) > self.hparams.batch_size,
                          persistent_workers=False)

    def train_dataloader(self) -> DataLoader:
        return self._loader("train", True)

    def val_dataloader(self) -> DataLoader:
        return self._loader(self.hparams.eval_split, False)

    def test_dataloader(self) -> DataLoader:
        return self._loader("test", False)

    def predict_dataloader(self) -> DataLoader:
        return self._loader(self.hparams.eval_split, False)

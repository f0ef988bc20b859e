"""The geometry-free baselines of Table 1 and of the paper's "Geometry or semantics?" section.

Each ignores the spatial layout: a scene becomes one normalised histogram, classified with
scikit-learn (docs/facts.md section 10).

- ``colour_histogram``: 30 bins = 10 equal-width bins per RGB channel (bin ``v * 10 // 256``,
  so bin b holds values in [25.6 b, 25.6 (b + 1))), the three channel histograms concatenated
  in R, G, B order; the vector is normalised to sum 1 (each channel block sums to 1/3). The
  paper's "30-bin colour histogram" read as 3 x 10: a joint histogram cannot have 30 cells
  over three equally binned channels. All points of the scan count. 1-nearest neighbour
  (Euclidean), the paper's choice; a seeded Random Forest on the same features is logged
  beside it (``rf/*`` metrics, ``predictions_rf.csv``) because the paper reports that 1-NN
  was slightly better.
- ``class_histogram_oracle``: normalised histogram of the ground-truth semantic train ids
  (20 bins) over the scan's labelled points (IGNORE points left out) -> Random Forest.
- ``class_histogram_predicted``: the same with the labels the finished multi-task network
  (row ``multitask_color``, same MLflow experiment, profile, seed and data; its checkpoint of the
  best validation segmentation, ``best_seg.ckpt``, where the run has one) predicts for every
  point of every train and val scan (each point takes the label of its voxel) -> Random Forest.
- ``class_histogram_oracle_128`` / ``class_histogram_predicted_128``: the same on the first
  128 points of the cached FPS order (``params: {num_points: N}`` changes the count). The
  predicted one needs a segmentation network trained on such clouds: ``params.source_row``
  (a finished row of the experiment) or ``params.checkpoint`` (a path).

The Random Forest is scikit-learn's default (100 trees), seeded with the run's seed; both
classifiers can be tuned through a row's ``params`` (``n_estimators``, ``max_depth``).
The split is the deep models' one: ``ScanNetDataModule`` built from the profile's ``data:``
settings, fit on ``train``, evaluated on ``data.eval_split`` (``val``) and, where the data has a
labelled test list, on its test scans too (``test/*``, ``test_predictions.csv``, as a deep row's
test at its best epoch). Metrics come from :class:`models.metrics.SceneTypeMetrics`, so the
numbers mean what they mean for every other row; a baseline has no epochs, so ``val_best/*`` =
``val_last/*`` = ``val/*``.
"""
from __future__ import annotations

import functools
import json
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import yaml

from benchmark.errors import RunTakenOver
from datamodules.scannet import IGNORE, NUM_SCENE_TYPES, NUM_SEMANTIC_CLASSES

COLOUR_BINS_PER_CHANNEL = 10
COLOUR_FEATURES = 3 * COLOUR_BINS_PER_CHANNEL  # the paper's 30 bins
DEFAULT_SOURCE_ROW = "multitask_color"
SPARSE_POINTS = 128  # the paper's "Geometry or semantics?" point count
_SPLIT_KEYS = ("split", "val_fraction", "split_seed", "cache_dir", "eval_split", "test_list")


class BaselineError(RuntimeError):
    """An expected fault: unknown baseline, missing source run or checkpoint, empty split."""


# --- features ----------------------------------------------------------------------------------
def colour_histogram(rgb: np.ndarray, bins: int = COLOUR_BINS_PER_CHANNEL) -> np.ndarray:
    """(3 * bins,) float64: per-channel equal-width histograms of uint8 colours, summing to 1."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 2 or rgb.shape[1] != 3:
        raise ValueError(f"rgb must be (N, 3), got {rgb.shape}")
    idx = rgb.astype(np.int64) * bins // 256
    hist = np.concatenate([np.bincount(idx[:, c], minlength=bins) for c in range(3)]).astype(np.float64)
    total = hist.sum()
    return hist / total if total > 0 else hist


def class_histogram(labels: np.ndarray, num_classes: int = NUM_SEMANTIC_CLASSES) -> np.ndarray:
    """(num_classes,) float64: frequency of each semantic train id; other ids (IGNORE) skipped."""
    labels = np.asarray(labels).reshape(-1).astype(np.int64)
    labels = labels[(labels >= 0) & (labels < num_classes)]
    hist = np.bincount(labels, minlength=num_classes).astype(np.float64)
    return hist / len(labels) if len(labels) else hist


# --- data: the deep models' split ----------------------------------------------------------------
def data_settings(profile: str, data_root: Path, overrides: list[str] | None = None,
                  extra: dict | None = None) -> dict:
    """The run's resolved ``data:`` section (profile, ``--data.KEY VALUE`` overrides) and a row's
    ``params.data``."""
    from benchmark.store.config import resolve

    odd = [a for a in (overrides or []) if a.startswith("--") and not a.startswith("--data.")]
    if odd:
        raise BaselineError(f"baselines accept only --data.* overrides, got {odd[0]!r}")
    data = dict(resolve(profile, [], overrides).get("data") or {})
    data.update(extra or {})
    data["data_root"] = str(data_root)
    return data


def make_split(data: dict) -> tuple[Path, list[str], list[str], list[str]]:
    """(cache dir, train ids, evaluation ids, labelled test ids or none) exactly as
    ScanNetDataModule splits them."""
    from datamodules.datamodule import ScanNetDataModule

    kw = {k: data[k] for k in _SPLIT_KEYS if data.get(k) is not None}
    dm = ScanNetDataModule(data_root=data["data_root"], **kw)
    dm.setup()
    train, evaluated = dm.splits["train"], dm.splits[dm.hparams.eval_split]
    if not train or not evaluated:
        raise BaselineError(f"split {dm.hparams.split} of {dm.cache_dir} has {len(train)} train and "
                            f"{len(evaluated)} {dm.hparams.eval_split} scans")
    return dm.cache_dir, list(train), list(evaluated), list(dm.splits["test"]) if dm.labelled_test else []


def _load(cache_dir: Path, sid: str) -> dict:
    from datamodules.prepare import load_cached

    return load_cached(Path(cache_dir) / f"{sid}.npz")


def _prefix(d: dict, num_points: int | None) -> np.ndarray:
    """Indices of the points a baseline sees: all, or the first ``num_points`` of the FPS order."""
    return np.arange(len(d["xyz"])) if num_points is None else d["fps"][:num_points]


# --- classifiers and scores ------------------------------------------------------------------------
def make_classifier(kind: str, seed: int, params: dict | None = None):
    params = params or {}
    if kind == "knn":
        from sklearn.neighbors import KNeighborsClassifier

        # brute force: exact distances, ties resolved by training order whatever the data size
        return KNeighborsClassifier(n_neighbors=int(params.get("k", 1)), algorithm="brute")
    if kind == "rf":
        from sklearn.ensemble import RandomForestClassifier

        return RandomForestClassifier(n_estimators=int(params.get("n_estimators", 100)),
                                      max_depth=params.get("max_depth"), random_state=seed, n_jobs=1)
    raise BaselineError(f"unknown classifier {kind!r} (knn or rf)")


@functools.cache
def _say_few_scans(n: int, types: int) -> None:
    print(f"note: the baselines train on {n} scans of {types} scene types (more types than half the scans: a dry "
          f"run or a tiny set), so their numbers mean nothing", flush=True)


def fit_predict(kind: str, x_train: np.ndarray, y_train: np.ndarray, x_eval: np.ndarray, seed: int,
                params: dict | None = None) -> np.ndarray:
    """(n_eval, 21) class probabilities over ScanNet ids 1..21 (columns of unseen types are 0)."""
    import warnings

    clf = make_classifier(kind, seed, params)
    types = len(np.unique(y_train))
    if types > 0.5 * len(y_train):
        _say_few_scans(len(y_train), types)
    with warnings.catch_warnings():  # said once above, not at every fit (a dry run printed it 507 times)
        warnings.filterwarnings("ignore", message=".*number of unique classes is greater than 50%.*")
        clf.fit(x_train, y_train)
    probs = np.zeros((len(x_eval), NUM_SCENE_TYPES))
    probs[:, np.asarray(clf.classes_, dtype=np.int64) - 1] = clf.predict_proba(x_eval)
    return probs


def scores(probs: np.ndarray, targets: np.ndarray) -> tuple[dict[str, float], np.ndarray]:
    """(scalar metrics, 21 x 21 confusion) from SceneTypeMetrics; targets are ScanNet ids, 0 = unknown."""

    from models.metrics import SceneTypeMetrics

    metric = SceneTypeMetrics()
    t = torch.as_tensor(np.asarray(targets, dtype=np.int64) - 1)
    t[t < 0] = IGNORE
    metric.update(torch.as_tensor(probs.argmax(1)), t)
    values = metric.compute()
    scalars = {k: float(v) for k, v in values.items() if torch.is_tensor(v) and v.ndim == 0}
    return scalars, values["confmat"].numpy()


@dataclass
class Evaluation:
    """One classifier's result on the evaluation scenes."""

    classifier: str
    metrics: dict[str, float]
    confusion: np.ndarray
    rows: list  # (scene_id, target ScanNet id, probs[21]) for provenance.predictions_frame


@dataclass
class BaselineResult:
    baseline: str
    main: Evaluation
    others: dict[str, Evaluation] = field(default_factory=dict)
    settings: dict = field(default_factory=dict)  # what determined the numbers (logged as params)
    tags: dict = field(default_factory=dict)
    test: Evaluation | None = None  # the main classifier on the labelled test scans, if any


def _evaluate(kind: str, x_train, y_train, x_eval, y_eval, eval_ids, seed, params) -> Evaluation:
    keep = y_train > 0  # scans of unknown type cannot teach a classifier anything
    if not keep.any():
        raise BaselineError("no training scan has a known scene type")
    probs = fit_predict(kind, x_train[keep], y_train[keep], x_eval, seed, params)
    metrics, cm = scores(probs, y_eval)
    rows = [(sid, int(t), p.tolist()) for sid, t, p in zip(eval_ids, y_eval, probs)]
    return Evaluation(kind, metrics, cm, rows)


def histogram_baseline(features: dict[str, np.ndarray], targets: dict[str, int], train_ids: list[str],
                       eval_ids: list[str], seed: int, classifier: str = "rf", compare: tuple[str, ...] = (),
                       params: dict | None = None) -> tuple[Evaluation, dict[str, Evaluation]]:
    """Fit ``classifier`` (and each of ``compare``) on the train histograms, score the eval ones."""
    x_train = np.stack([features[s] for s in train_ids])
    y_train = np.array([targets[s] for s in train_ids], dtype=np.int64)
    x_eval = np.stack([features[s] for s in eval_ids])
    y_eval = np.array([targets[s] for s in eval_ids], dtype=np.int64)
    main = _evaluate(classifier, x_train, y_train, x_eval, y_eval, eval_ids, seed, params)
    others = {k: _evaluate(k, x_train, y_train, x_eval, y_eval, eval_ids, seed, params) for k in compare}
    return main, others


# --- predicted semantic labels ---------------------------------------------------------------------
def load_segmentation_model(checkpoint_path: str | Path, model_cls=None, trusted: bool = False,
                            map_location="cpu"):
    """The segmentation network of a predicted-label baseline (benchmark.train.checkpoints.load_module)."""
    from benchmark.errors import UsageError
    from benchmark.train.checkpoints import load_module

    try:
        return load_module(checkpoint_path, model_cls, trusted, map_location)
    except UsageError as e:
        raise BaselineError(str(e)) from None


def _voxel_keys(xyz: np.ndarray, voxel_size: float) -> np.ndarray:
    # The same expression as datamodules.preprocess.voxelize_random, on the same float32 values,
    # so a point and the voxel's representative land in the same cell.
    return np.floor(xyz / voxel_size).astype(np.int64)


def _label_by_voxel(xyz: np.ndarray, rep_xyz: np.ndarray, rep_labels: np.ndarray, voxel_size: float) -> np.ndarray:
    """Every point takes the label of the representative point of its voxel."""
    keys = np.concatenate([_voxel_keys(xyz, voxel_size), _voxel_keys(rep_xyz, voxel_size)])
    _, inv = np.unique(keys, axis=0, return_inverse=True)
    inv = inv.reshape(-1)
    lookup = np.full(inv.max() + 1, -1, dtype=np.int64)
    lookup[inv[len(xyz):]] = rep_labels
    out = lookup[inv[: len(xyz)]]
    if (out < 0).any():
        raise BaselineError(f"{int((out < 0).sum())} points fell in voxels without a representative")
    return out


def _sample(d: dict, sid: str, num_points: int | None, voxel_size: float | None, use_color: bool,
            seed: int) -> tuple[dict, np.ndarray]:
    """The network's evaluation input for one scene (datamodules.preprocess, as the data module
    builds it) and the centred points whose labels are returned: the FPS prefix, or all points."""
    from datamodules.preprocess import centre_xy, evaluation_rng, network_input, select_points

    rng = evaluation_rng(seed, sid)
    scene = select_points({k: d[k] for k in ("xyz", "rgb", "sem", "scene_type", "fps")}, num_points, rng)
    # centre_xy of the same points is the frame network_input puts the representatives in
    return (network_input(scene, sid, voxel_size=voxel_size, use_color=use_color, rng=rng),
            centre_xy(scene["xyz"]))


def predict_semantic_labels(checkpoint_path: str | Path, data_module_kwargs: dict, scene_ids: list[str], *,
                            num_points: int | None = None, model=None, model_cls=None, trusted: bool = False,
                            device: str | None = None, batch_size: int | None = None) -> dict[str, np.ndarray]:
    """scene id -> int64 predicted semantic train id (0..19) per point.

    ``data_module_kwargs`` are ScanNetDataModule arguments (data_root or cache_dir, input,
    voxel_size, use_color, seed, batch_size). With ``input='voxels'`` the network sees one
    random point per voxel and every point of the scan gets its voxel's label; with
    ``input='points'`` it sees the first ``num_points`` of the FPS order and those points are
    labelled. ``num_points`` (argument, else the kwargs' value for point input) limits the
    scan to that FPS prefix before voxelisation (the sparsity studies: first downsample, then
    voxelise). The model's ``forward(batch)`` returns ``(scene_logits, sem_logits)`` with
    per-point ``sem_logits`` (P, 20). ``model`` skips loading (a module already in memory).
    """

    from datamodules.batch import collate
    from datamodules.datamodule import ScanNetDataModule

    dm = ScanNetDataModule(**data_module_kwargs)
    hp = dm.hparams
    voxel_size = hp.voxel_size if hp.input == "voxels" else None
    if hp.input == "voxels" and voxel_size is None:
        raise BaselineError("input='voxels' needs a voxel_size")
    if num_points is None:  # the data module's own selection, as in training and evaluation
        num_points = hp.num_points if hp.input == "points" else hp.voxel_num_points
    device = device or ("cuda" if torch.cuda.is_available() else "cpu")
    net = model if model is not None else load_segmentation_model(checkpoint_path, model_cls, trusted, device)
    net = net.to(device).eval()
    bs = int(batch_size or hp.batch_size or 1)
    out: dict[str, np.ndarray] = {}
    with torch.inference_mode():
        for start in range(0, len(scene_ids), bs):
            chunk = scene_ids[start:start + bs]
            scenes = [_load(dm.cache_dir, sid) for sid in chunk]
            made = [_sample(d, sid, num_points, voxel_size, hp.use_color, hp.seed) for d, sid in zip(scenes, chunk)]
            batch = collate([m[0] for m in made]).to(device)
            result = net(batch)
            sem_logits = result[1] if isinstance(result, (tuple, list)) else result
            if sem_logits.shape[0] != len(batch.xyz):
                raise BaselineError(f"segmentation logits for {sem_logits.shape[0]} of {len(batch.xyz)} points")
            labels = sem_logits.argmax(1).cpu().numpy().astype(np.int64)
            offsets = batch.offsets.cpu().numpy()
            for b, (sample, points) in enumerate(made):
                lab = labels[offsets[b]:offsets[b + 1]]
                out[sample["scene_id"]] = (lab if voxel_size is None
                                           else _label_by_voxel(points, sample["xyz"], lab, voxel_size))
    return out


def find_source_run(spec, row: str):
    """The FINISHED MLflow run of ``row`` that ``spec`` waits for (its run key, when ``spec`` came from
    run_specs), else the newest one of ``row`` in the experiment of ``spec`` with its profile, seed
    and data (the fingerprint of the data it was trained on); or BaselineError."""
    from benchmark.store import tracking as T

    key = spec.after_keys.get(row)
    if key:  # the run of the row's current config, not an older one of the same row and seed
        tags = {T.RUN_KEY: key}
    else:
        tags = {T.ROW: row, T.PROFILE: spec.profile, T.SEED: str(spec.seed)}
        if spec.data.get("fingerprint"):
            tags[T.DATA_FINGERPRINT] = spec.data["fingerprint"]
    run = T.finished(spec.experiment, **tags)
    if run is None:
        raise BaselineError(f"no finished run of row {row!r} (profile {spec.profile}, seed {spec.seed}, this data) "
                            f"in MLflow experiment {spec.experiment!r}: train it first")
    return run


# The data settings of a segmentation network that its predicted labels depend on.
NETWORK_DATA_KEYS = ("input", "voxel_size", "use_color", "num_points", "voxel_num_points", "batch_size")


def _run_data_kwargs(run) -> dict:
    """The data settings the source network was trained with, from its logged config params."""
    out = {}
    for key in NETWORK_DATA_KEYS:
        raw = run.data.params.get(f"data.{key}")
        if raw is None:
            continue
        try:
            out[key] = json.loads(raw)
        except ValueError:
            out[key] = raw
    return out


# --- the baselines -----------------------------------------------------------------------------------
BASELINES = ("colour_histogram", "class_histogram_oracle", "class_histogram_predicted",
             "class_histogram_oracle_128", "class_histogram_predicted_128")


def evaluate_baseline(name: str, data: dict, seed: int, params: dict | None = None, *,
                      checkpoint: str | Path | None = None, predict_kwargs: dict | None = None,
                      trusted: bool = False) -> BaselineResult:
    """Compute one baseline on the split of ``data`` (see :func:`data_settings`); nothing is logged.

    The predicted variants need ``checkpoint`` (the segmentation network; ``trusted`` as in
    :func:`load_segmentation_model`) and take the network's data settings in
    ``predict_kwargs`` (ScanNetDataModule arguments).
    """
    if name not in BASELINES:
        raise BaselineError(f"unknown baseline {name!r}; choose one of {', '.join(BASELINES)}")
    params = dict(params or {})
    cache_dir, train_ids, eval_ids, test_ids = make_split(data)
    ids = train_ids + eval_ids + test_ids
    sparse = name.endswith("_128")
    num_points = int(params.get("num_points", SPARSE_POINTS)) if sparse else params.get("num_points")
    settings = {"baseline": name, "split": data.get("split", "rooms"), "num_points": num_points or "all",
                "n_train": len(train_ids), "n_eval": len(eval_ids), "n_test": len(test_ids), "seed": seed}
    targets, features = {}, {}
    tags: dict = {}
    if name == "colour_histogram":
        for sid in ids:
            d = _load(cache_dir, sid)
            targets[sid], features[sid] = int(d["scene_type"]), colour_histogram(d["rgb"][_prefix(d, num_points)])
        settings.update(feature="rgb histogram, 10 equal-width bins per channel, concatenated, sum 1")
        classifier, compare = params.get("classifier", "knn"), ("rf",)
    elif name.startswith("class_histogram_oracle"):
        for sid in ids:
            d = _load(cache_dir, sid)
            targets[sid], features[sid] = int(d["scene_type"]), class_histogram(d["sem"][_prefix(d, num_points)])
        settings.update(feature="ground-truth semantic class histogram (20 classes), sum 1")
        classifier, compare = params.get("classifier", "rf"), ()
    else:
        if checkpoint is None:
            raise BaselineError(f"{name} needs the segmentation network's checkpoint")
        kw = {**{k: data[k] for k in ("data_root", "cache_dir", "batch_size") if data.get(k) is not None},
              "input": "voxels", "use_color": True, "voxel_size": data.get("voxel_size"), "seed": seed,
              **(predict_kwargs or {})}
        t0 = time.time()
        labels = predict_semantic_labels(checkpoint, kw, ids, num_points=num_points, trusted=trusted)
        for sid in ids:
            targets[sid], features[sid] = int(_load(cache_dir, sid)["scene_type"]), class_histogram(labels[sid])
        settings.update(feature="predicted semantic class histogram (20 classes), sum 1",
                        segmentation_input=kw["input"], segmentation_voxel_size=kw.get("voxel_size"),
                        segmentation_use_color=kw["use_color"], predict_seconds=round(time.time() - t0, 1))
        tags["checkpoint"] = str(checkpoint)
        classifier, compare = params.get("classifier", "rf"), ()
    clf_params = {k: params[k] for k in ("k", "n_estimators", "max_depth") if k in params}
    main, others = histogram_baseline(features, targets, train_ids, eval_ids, seed, classifier, compare, clf_params)
    test = histogram_baseline(features, targets, train_ids, test_ids, seed, classifier, (), clf_params)[0] \
        if test_ids else None
    settings.update(classifier=classifier, compare=",".join(compare) or "-",
                    **{f"classifier.{k}": v for k, v in clf_params.items()})
    return BaselineResult(name, main, others, settings, tags, test)


# --- MLflow ------------------------------------------------------------------------------------------
def _log_evaluation(client, run_id: str, ev: Evaluation, tmp: Path, suffix: str = "", prefix: str = "") -> None:
    from benchmark.train.provenance import predictions_frame

    names = [f"{prefix}predictions{suffix}.csv"] + ([] if suffix or prefix else ["predictions_last.csv"])
    for n in names:
        predictions_frame(ev.rows).to_csv(tmp / n, index=False)
        client.log_artifact(run_id, str(tmp / n))
    try:
        from models.metrics import plot_confusion
    except ImportError:
        return
    title = f"{ev.classifier}: {int(ev.confusion.sum())} scans"
    png = plot_confusion(ev.confusion, tmp / f"confusion{suffix}{'_test' if prefix else ''}.png", title=title)
    client.log_artifact(run_id, str(png))
    names = [png.name]
    if not suffix and not prefix:
        last = tmp / "confusion_last.png"
        last.write_bytes(png.read_bytes())
        client.log_artifact(run_id, str(last))
        names.append(last.name)
    for n in names:  # so that a run record can draw it again (benchmark/store/records.py)
        client.set_tag(run_id, f"figure_title.{n}", title)


def log_result(client, run_id: str, result: BaselineResult) -> None:
    from mlflow.entities import Metric, Param

    now = int(time.time() * 1000)
    from benchmark.train.callbacks import headline

    metrics = [Metric("val_best/epoch", 0.0, now, 0)]
    metrics += [Metric(k, v, now, 0) for k, v in headline(result.main.metrics.get("acc"),
                                                          result.main.metrics.get("miou"), None, None).items()]
    for k, v in result.main.metrics.items():
        metrics += [Metric(f"{p}/{k}", v, now, 0) for p in ("val", "val_best", "val_last")]
    for name, ev in result.others.items():
        metrics += [Metric(f"{name}/{k}", v, now, 0) for k, v in ev.metrics.items()]
    if result.test is not None:
        metrics += [Metric(f"test/{k}", v, now, 0) for k, v in result.test.metrics.items()]
        metrics += [Metric(f"test_{k}", result.test.metrics[k], now, 0) for k in ("acc", "miou")]
    params = [Param(f"baseline.{k}", str(v)) for k, v in result.settings.items() if k != "predict_seconds"]
    for i in range(0, len(metrics), 500):
        client.log_batch(run_id, metrics=metrics[i:i + 500])
    client.log_batch(run_id, params=params)
    for k, v in result.tags.items():
        client.set_tag(run_id, k, str(v))
    if "predict_seconds" in result.settings:
        client.log_metric(run_id, "predict_seconds", float(result.settings["predict_seconds"]), now, 0)
    with tempfile.TemporaryDirectory() as tmp:
        _log_evaluation(client, run_id, result.main, Path(tmp))
        for name, ev in result.others.items():
            _log_evaluation(client, run_id, ev, Path(tmp), suffix=f"_{name}")
        if result.test is not None:
            _log_evaluation(client, run_id, result.test, Path(tmp), prefix="test_")


def _source(spec) -> tuple[Path, dict, dict, bool]:
    """(checkpoint, segmentation data kwargs, provenance tags, trusted) of a predicted variant.

    A checkpoint found through our own finished MLflow run was written by this suite: trusted.
    A path given in ``params.checkpoint`` is trusted only with ``params.trusted: true``.
    """
    params = spec.params or {}
    kw: dict = {}
    if params.get("checkpoint"):
        ckpt, tags, trusted = Path(params["checkpoint"]), {}, bool(params.get("trusted", False))
    else:
        row = params.get("source_row") or (spec.after[0] if spec.after else None)
        if row is None and spec.baseline == "class_histogram_predicted":
            row = DEFAULT_SOURCE_ROW
        if row is None:
            raise BaselineError(f"{spec.row}: {spec.baseline} needs params.source_row or params.checkpoint "
                                f"(a segmentation network trained on {SPARSE_POINTS}-point clouds)")
        run = find_source_run(spec, row)
        if "run_dir" not in run.data.tags:
            raise BaselineError(f"run {run.info.run_id} of row {row!r} has no run_dir tag")
        run_dir = Path(run.data.tags["run_dir"])
        ckpt = run_dir / "best_seg.ckpt" if (run_dir / "best_seg.ckpt").is_file() else run_dir / "best.ckpt"
        kw = _run_data_kwargs(run)
        tags, trusted = {"source_row": row, "source_run_id": run.info.run_id}, True
    if spec.baseline.endswith("_128"):
        kw.pop("num_points", None)  # the baseline's own count applies
        kw.pop("voxel_num_points", None)
    kw.update(params.get("segmentation_data") or {})
    return ckpt, kw, tags, trusted


def run_baseline(spec, data_root: Path, lost: Callable[[], bool] | None = None) -> str:
    """Compute the baseline of ``spec`` (a benchmark.experiments.specs.RunSpec) and record it in MLflow.

    The run carries the deep rows' tags (run_key among them: ``scenebench run`` finds it by
    that), metrics and ``predictions.csv``; it ends FINISHED, or FAILED when anything raises
    (the error is re-raised). ``lost()`` true once the result is computed (the runner's claim on
    the run expired meanwhile): the run ends FAILED with RunTakenOver, and the taker's result
    stands alone. Returns the MLflow run id.
    """
    from benchmark.store.tracking import recorded_run
    from benchmark.train.provenance import config_hash, run_tags

    params = dict(spec.params or {})
    data = data_settings(spec.profile, Path(data_root), spec.overrides, params.pop("data", None))
    identity = {"baseline": spec.baseline, "params": params,
                "data": {k: data.get(k) for k in (*_SPLIT_KEYS, "voxel_size") if k != "cache_dir"}}
    tags = run_tags(spec.experiment, spec.row, spec.profile, spec.seed, spec.run_key, data_root, "baseline",
                    cache_dir=data.get("cache_dir"), config_hash=config_hash(identity), params_m="-", baseline=spec.baseline, method=spec.method,
                    input=spec.input)
    with recorded_run(spec.experiment, spec.row, tags) as (client, run_id):
        client.log_text(run_id, yaml.safe_dump({"baseline": spec.baseline, "params": params, "data": data},
                                               sort_keys=False), "config.yaml")
        checkpoint, predict_kwargs, trusted = None, None, False
        if "predicted" in spec.baseline:
            checkpoint, predict_kwargs, source_tags, trusted = _source(spec)
            for k, v in source_tags.items():
                client.set_tag(run_id, k, v)
        t0 = time.time()
        result = evaluate_baseline(spec.baseline, data, spec.seed, params, checkpoint=checkpoint,
                                   predict_kwargs=predict_kwargs, trusted=trusted)
        if lost is not None and lost():
            raise RunTakenOver(f"{spec.row} seed {spec.seed}: another runner took the run over")
        log_result(client, run_id, result)
        m = result.main.metrics
        extra = "".join(f", {k} acc {v.metrics['acc']:.3f}" for k, v in result.others.items())
        print(f"[{spec.experiment}] {spec.row}: {result.main.classifier} acc {m['acc']:.3f} miou {m['miou']:.3f}"
              f"{extra}" + (f", test acc {result.test.metrics['acc']:.3f}" if result.test is not None else "")
              + f" ({result.settings['n_train']} train / {result.settings['n_eval']} eval"
              + (f" / {result.settings['n_test']} test" if result.test is not None else "") + " scans, "
              f"{time.time() - t0:.1f} s)", flush=True)
    return run_id

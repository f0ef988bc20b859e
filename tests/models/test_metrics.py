import math
import os
import socket

import numpy as np
import pytest
import torch

from datamodules.scannet import BENCHMARK_SCENE_TYPES, SHORT_NAMES
from models.metrics import SceneTypeMetrics, confusion_matrix, plot_confusion, scene_type_scores

# Hand-made example, in ScanNet ids (ground truth -> prediction); class index = id - 1.
# Benchmark ids: 1 2 3 4 8 9 13 14 15 16 18 20 21; 5 (classroom) is not one of them.
EXAMPLE = [
    (2, 2), (2, 2),  # bathroom, right twice
    (2, 3),  # bathroom taken for a bedroom
    (3, 3),  # bedroom, right
    (3, 5),  # bedroom predicted as classroom: "unknown" to the official script
    (18, 18),  # office, right
    (5, 18),  # classroom (not evaluated officially) predicted as office
    (5, 5),  # classroom, right: counts for accuracy only
    (8, 2),  # conference room taken for a bathroom
    (13, 14),  # hallway taken for a kitchen (kitchen has no ground truth)
    (None, 3),  # unknown type (-100): ignored everywhere
]
# Accuracy: 10 labelled scans, 5 right -> 0.5.
#
# Official protocol (ground truth in the 13 only: the 8 scans with gt 2, 3, 18, 8, 13):
#   bathroom   TP 2, FN 1 (->3), FP 1 (conference->2)          IoU 2/4 = 0.5,  recall 2/3
#   bedroom    TP 1, FN 1 (->5 unknown), FP 1 (bathroom->3)     IoU 1/3,        recall 1/2
#   office     TP 1, FN 0, FP 0 (classroom->18 is not counted)  IoU 1,          recall 1
#   conference TP 0, FN 1                                        IoU 0,          recall 0
#   hallway    TP 0, FN 1                                        IoU 0,          recall 0
#   kitchen    TP 0, FN 0, FP 1 (hallway->14)                    IoU 0,          recall NaN (no gt)
#   the other 7 benchmark classes: nothing at all                IoU NaN,        recall NaN
#   mIoU    = (0.5 + 1/3 + 1 + 0 + 0 + 0) / 6 = 11/36
#   mrecall = (2/3 + 1/2 + 1 + 0 + 0) / 5     = 13/30
#
# Authors' protocol (full 21 x 21 matrix, all 13 classes averaged, empty = 0):
#   bathroom   row 3, column 3 (2, 2, conference) -> IoU 2/(3+3-2) = 0.5, recall 2/3
#   bedroom    row 2, column 2 (bathroom, bedroom; the -100 scan is out) -> IoU 1/3, recall 1/2
#   office     row 1, column 2 (office, classroom) -> IoU 1/(1+2-1) = 0.5, recall 1
#   everything else 0
#   mIoU    = (0.5 + 1/3 + 0.5) / 13 = 4/39
#   mrecall = (2/3 + 1/2 + 1) / 13   = 1/6
EXPECTED = {
    "acc": 0.5, "miou": 11 / 36, "mrecall": 13 / 30, "miou_authors": 4 / 39, "mrecall_authors": 1 / 6,
    "iou/bathroom": 0.5, "recall/bathroom": 2 / 3, "iou/bedroom": 1 / 3, "recall/bedroom": 0.5,
    "iou/office": 1.0, "recall/office": 1.0, "iou/conference room": 0.0, "recall/conference room": 0.0,
    "iou/hallway": 0.0, "recall/hallway": 0.0, "iou/kitchen": 0.0, "recall/kitchen": math.nan,
    "iou/apartment": math.nan, "recall/apartment": math.nan, "iou/misc": math.nan,
    "iou_authors/bathroom": 0.5, "iou_authors/bedroom": 1 / 3, "iou_authors/office": 0.5,
    "recall_authors/office": 1.0, "iou_authors/kitchen": 0.0, "recall_authors/kitchen": 0.0,
    "iou_authors/apartment": 0.0, "recall_authors/apartment": 0.0,
}


def _tensors(pairs):
    target = torch.tensor([-100 if g is None else g - 1 for g, _ in pairs])
    pred = torch.tensor([p - 1 for _, p in pairs])
    return pred, target


def _assert_matches(out, expected):
    for key, value in expected.items():
        got = float(out[key])
        if math.isnan(value):
            assert math.isnan(got), key
        else:
            assert got == pytest.approx(value, abs=1e-12), key


def test_hand_computed_example_both_protocols():
    pred, target = _tensors(EXAMPLE)
    m = SceneTypeMetrics()
    m.update(pred, target)
    out = m.compute()
    _assert_matches(out, EXPECTED)
    cm = out["confmat"]
    assert cm.shape == (21, 21) and int(cm.sum()) == 10
    assert int(cm[1, 1]) == 2 and int(cm[4, 17]) == 1 and int(cm[12, 13]) == 1
    expected_keys = {f"{kind}/{SHORT_NAMES[i]}" for i in BENCHMARK_SCENE_TYPES
                     for kind in ("iou", "recall", "iou_authors", "recall_authors")}
    assert expected_keys <= set(out) and len([k for k in out if "/" in k]) == 4 * 13


def test_scores_accept_logits():
    pred, target = _tensors(EXAMPLE)
    logits = torch.randn(len(pred), 21)
    logits[torch.arange(len(pred)), pred] = 10.0
    m = SceneTypeMetrics()
    m.update(logits, target)
    _assert_matches(m.compute(), EXPECTED)


def test_accumulation_over_updates_equals_one_update_and_reset():
    pred, target = _tensors(EXAMPLE)
    m = SceneTypeMetrics()
    for chunk in ([0, 1, 2], [3], [4, 5, 6, 7], [8, 9, 10]):
        m.update(pred[chunk], target[chunk])
    _assert_matches(m.compute(), EXPECTED)
    m.reset()
    assert int(m.confmat.sum()) == 0
    m.update(torch.tensor([0, 1]), torch.tensor([0, 0]))  # two apartments, one taken for a bathroom
    out = m.compute()
    assert float(out["acc"]) == 0.5 and float(out["recall/apartment"]) == 0.5
    # apartment IoU 1/2; bathroom 0/1 (one false positive, so defined); the rest NaN
    assert float(out["iou/bathroom"]) == 0.0 and math.isnan(float(out["recall/bathroom"]))
    assert float(out["miou"]) == 0.25 and float(out["mrecall"]) == 0.5
    assert math.isnan(float(out["iou/office"]))


def test_merge_state_sums_like_ddp():
    pred, target = _tensors(EXAMPLE)
    a, b = SceneTypeMetrics(), SceneTypeMetrics()
    a.update(pred[:5], target[:5])
    b.update(pred[5:], target[5:])
    a.merge_state(b)
    _assert_matches(a.compute(), EXPECTED)
    assert a._reductions["confmat"] is not None


def _brute_force(pairs):
    """Per-scan counting straight from the definitions in docs/facts.md section 4."""
    bench = set(BENCHMARK_SCENE_TYPES)
    labelled = [(g, p) for g, p in pairs if g is not None]
    acc = sum(g == p for g, p in labelled) / len(labelled)
    iou, rec, iou_a, rec_a = [], [], [], []
    for c in BENCHMARK_SCENE_TYPES:
        tp = sum(g == c and p == c for g, p in labelled)
        fn = sum(g == c and p != c for g, p in labelled)
        fp_official = sum(g in bench and g != c and p == c for g, p in labelled)
        fp_all = sum(g != c and p == c for g, p in labelled)
        iou.append(tp / (tp + fp_official + fn) if tp + fp_official + fn else math.nan)
        rec.append(tp / (tp + fn) if tp + fn else math.nan)
        iou_a.append(tp / (tp + fp_all + fn) if tp + fp_all + fn else 0.0)
        rec_a.append(tp / (tp + fn) if tp + fn else 0.0)
    return {"acc": acc, "miou": np.nanmean(iou), "mrecall": np.nanmean(rec),
            "miou_authors": np.mean(iou_a), "mrecall_authors": np.mean(rec_a)}


@pytest.mark.parametrize("seed", range(5))
def test_random_predictions_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    n = 200
    gt = rng.integers(1, 22, n)
    pred = np.where(rng.random(n) < 0.5, gt, rng.integers(1, 22, n))
    pairs = [(None if rng.random() < 0.05 else int(g), int(p)) for g, p in zip(gt, pred)]
    m = SceneTypeMetrics()
    m.update(*_tensors(pairs))
    _assert_matches(m.compute(), _brute_force(pairs))


def test_no_data_gives_nan_and_bad_input_raises():
    out = scene_type_scores(torch.zeros(21, 21, dtype=torch.long))
    assert all(math.isnan(float(out[k])) for k in ("acc", "miou", "mrecall"))
    assert float(out["miou_authors"]) == 0.0
    with pytest.raises(ValueError):
        confusion_matrix(torch.tensor([0, 1]), torch.tensor([0]))
    with pytest.raises(ValueError):
        confusion_matrix(torch.tensor([0]), torch.tensor([21]))
    with pytest.raises(ValueError):
        SceneTypeMetrics().update(torch.zeros(2, 20), torch.tensor([0, 1]))


def test_plot_confusion_writes_png(tmp_path):
    pred, target = _tensors(EXAMPLE)
    cm = confusion_matrix(target, pred)
    path = plot_confusion(cm, tmp_path / "figs" / "cm.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    import matplotlib.image

    img = matplotlib.image.imread(path)
    assert img.shape[0] > 500 and img.shape[1] > 500
    assert img[..., :3].std() > 0.05  # not a blank canvas


def _ddp_worker(rank, world, port, pairs, queue):
    import torch.distributed as dist

    os.environ.update(MASTER_ADDR="127.0.0.1", MASTER_PORT=str(port))
    dist.init_process_group("gloo", rank=rank, world_size=world)
    try:
        pred, target = _tensors(pairs)
        m = SceneTypeMetrics()
        m.update(pred[rank::world], target[rank::world])
        out = m.compute()
        queue.put((rank, {k: float(v) for k, v in out.items() if k != "confmat"}, out["confmat"].tolist()))
    finally:
        dist.destroy_process_group()


@pytest.mark.slow
def test_ddp_two_processes_reduce_to_the_whole():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    ctx = torch.multiprocessing.get_context("spawn")
    queue = ctx.Queue()
    procs = [ctx.Process(target=_ddp_worker, args=(r, 2, port, EXAMPLE, queue)) for r in range(2)]
    for p in procs:
        p.start()
    results = [queue.get(timeout=60) for _ in procs]
    for p in procs:
        p.join(timeout=30)
        assert p.exitcode == 0
    pred, target = _tensors(EXAMPLE)
    whole = confusion_matrix(target, pred).tolist()
    for _, scores, cm in results:
        assert cm == whole
        _assert_matches(scores, EXPECTED)

"""SceneTypeMetrics / official_scores against an independent port of ScanNet's official scene-type
evaluation (tests/helpers/official_scene_type.py), and Table 2's columns mapped onto its 13 classes."""
import math

import numpy as np
import pytest
import torch

from models.metrics import SceneTypeMetrics, confusion_matrix, official_scores
from tests.helpers import official_scene_type as official

NON_BENCHMARK = [i for i in range(1, 22) if i not in official.VALID_CLASS_IDS]  # 5 6 7 10 11 12 17 19


def _close(got, want):
    got = float(got)
    if math.isnan(want):
        return math.isnan(got)
    return got == pytest.approx(want, abs=1e-12)


def _random_scans(seed, n=150):
    """Ground truth ids (0 = unknown type) and predicted ids over all 21 types, with some benchmark
    classes absent from the ground truth: one of them still predicted, one never predicted."""
    rng = np.random.default_rng(seed)
    absent = list(rng.choice(official.VALID_CLASS_IDS, size=seed % 4, replace=False)) if seed else []
    present = [i for i in range(1, 22) if i not in absent]
    gt = rng.choice(present, n)
    pred = np.where(rng.random(n) < 0.4, gt, rng.integers(1, 22, n))
    if absent:
        pred[pred == absent[0]] = gt[pred == absent[0]]  # absent[0]: no ground truth, no prediction
    if len(absent) > 1:
        pred[:3] = absent[1]  # absent[1]: no ground truth, predicted (false positives only)
    gt[rng.random(n) < 0.05] = 0  # unknown scene type: skipped by both
    return gt, pred, absent


@pytest.mark.parametrize("seed", range(6))
def test_official_protocol_matches_an_independent_port_of_scannets_script(seed):
    gt, pred, absent = _random_scans(seed)
    ids = [f"scene{i:04d}_00" for i in range(len(gt))]
    want = official.evaluate(dict(zip(ids, pred.tolist())), dict(zip(ids, gt.tolist())))
    assert want["evaluated"] == int(np.isin(gt, official.VALID_CLASS_IDS).sum())

    m = SceneTypeMetrics()
    target = torch.as_tensor(np.where(gt > 0, gt - 1, -100))
    for chunk in np.array_split(np.arange(len(gt)), 4):  # accumulated over batches, as in validation
        m.update(torch.as_tensor(pred[chunk] - 1), target[chunk])
    out = m.compute()
    iou, recall = official_scores(out["confmat"])
    for j, c in enumerate(official.VALID_CLASS_IDS):
        name = official.TABLE2_COLUMN[c]
        assert _close(iou[j], want["iou"][c]) and _close(out[f"iou/{name}"], want["iou"][c]), (c, name)
        assert _close(recall[j], want["recall"][c]) and _close(out[f"recall/{name}"], want["recall"][c]), (c, name)
    assert _close(out["miou"], want["miou"]) and _close(out["mrecall"], want["mrecall"])
    assert sum(math.isnan(v) for v in want["recall"].values()) == len(absent)
    if not absent:  # every class defined: the means are plain means over the 13
        assert not any(math.isnan(v) for v in want["iou"].values())
        assert float(out["miou"]) == pytest.approx(sum(want["iou"].values()) / 13, abs=1e-12)
        assert float(out["mrecall"]) == pytest.approx(sum(want["recall"].values()) / 13, abs=1e-12)
    if absent:
        assert math.isnan(want["iou"][absent[0]]) and math.isnan(float(out[f"iou/{official.TABLE2_COLUMN[absent[0]]}"]))
    if len(absent) > 1:
        assert want["iou"][absent[1]] == 0.0 and float(out[f"iou/{official.TABLE2_COLUMN[absent[1]]}"]) == 0.0


def test_scans_outside_the_benchmark_classes_change_accuracy_only():
    gt, pred, _ = _random_scans(1)
    base = SceneTypeMetrics()
    base.update(torch.as_tensor(pred - 1), torch.as_tensor(np.where(gt > 0, gt - 1, -100)))
    extra = SceneTypeMetrics()
    extra.merge_state(base)
    other_gt = torch.tensor(NON_BENCHMARK * 3) - 1
    extra.update(torch.tensor([0, 1, 17, 20] * 6)[: len(other_gt)], other_gt)  # predicted as benchmark classes
    a, b = base.compute(), extra.compute()
    for k in a:
        if k.startswith(("iou/", "recall/")) or k in ("miou", "mrecall"):
            assert _close(b[k], float(a[k])), k
    assert float(b["acc"]) != float(a["acc"])


def test_a_prediction_outside_the_benchmark_is_wrong_but_no_false_positive():
    # two bathrooms: one right, one predicted as classroom (5), which is not a benchmark class
    cm = confusion_matrix(torch.tensor([1, 1]), torch.tensor([1, 4]))
    iou, recall = official_scores(cm)
    j = official.VALID_CLASS_IDS.index(2)
    want = official.evaluate({"a": 2, "b": 5}, {"a": 2, "b": 2})
    assert float(iou[j]) == want["iou"][2] == 0.5 and float(recall[j]) == want["recall"][2] == 0.5
    assert sum(not math.isnan(float(v)) for v in iou) == 1, "no other class is touched"


def test_table2_columns_are_the_13_benchmark_classes():
    from benchmark.report import PAPER_TABLE2_RECALL

    assert set(PAPER_TABLE2_RECALL) == set(official.TABLE2_COLUMN.values())
    assert len(PAPER_TABLE2_RECALL) == 13
    gt, pred, _ = _random_scans(3)
    ids = [f"s{i}" for i in range(len(gt))]
    want = official.evaluate(dict(zip(ids, pred.tolist())), dict(zip(ids, gt.tolist())))
    m = SceneTypeMetrics()
    m.update(torch.as_tensor(pred - 1), torch.as_tensor(np.where(gt > 0, gt - 1, -100)))
    out = m.compute()
    by_column = {name: c for c, name in official.TABLE2_COLUMN.items()}
    for col in PAPER_TABLE2_RECALL:  # report_table2 reads recall/<column> and iou/<column>
        assert _close(out[f"recall/{col}"], want["recall"][by_column[col]]), col
        assert _close(out[f"iou/{col}"], want["iou"][by_column[col]]), col
    # Table 2's "avg recall" (a NaN-skipping mean of its recall row) is the official mean recall
    row = [float(out[f"recall/{col}"]) for col in PAPER_TABLE2_RECALL]
    assert float(np.nanmean(row)) == pytest.approx(want["mrecall"], abs=1e-12)

"""benchmark.train.evaluate.submission_text: ScanNet's scene-type submission format, read back and scored by
an independent port of the official script (tests/helpers/official_scene_type.py)."""
import math
import re

import numpy as np
import pytest
import torch

from benchmark.train.evaluate import submission_text
from models.metrics import SceneTypeMetrics
from tests.helpers import official_scene_type as official


def _rows(seed, n=60):
    """(scene_id, target, probabilities) rows in shuffled order; every one of the 21 ids is the
    argmax of some row, and one row has a tie (the first maximum wins, as numpy's argmax)."""
    rng = np.random.default_rng(seed)
    sids = [f"scene{s:04d}_{r:02d}" for s, r in zip(rng.choice(800, n, replace=False), rng.integers(0, 3, n))]
    probs = rng.dirichlet(np.ones(21), n)
    for k in range(21):
        probs[k, k] = 2.0
    probs[21, [4, 9]] = 3.0  # tie between ids 5 and 10
    probs /= probs.sum(1, keepdims=True)
    targets = rng.integers(0, 22, n)  # 0: unknown type (withheld labels)
    order = rng.permutation(n)
    return [(sids[i], int(targets[i]), probs[i].tolist()) for i in order]


@pytest.mark.parametrize("seed", range(3))
def test_submission_lines_are_sorted_scene_ids_with_argmax_plus_one(seed):
    rows = _rows(seed)
    text = submission_text(rows)
    assert text.endswith("\n") and not text.endswith("\n\n")
    lines = text.splitlines()
    assert len(lines) == len(rows)
    assert all(re.fullmatch(r"scene\d{4}_\d{2} \d{1,2}", ln) for ln in lines)
    got = [(ln.split(" ")[0], int(ln.split(" ")[1])) for ln in lines]
    assert [sid for sid, _ in got] == sorted(r[0] for r in rows)
    by_sid = {r[0]: r[2] for r in rows}
    assert all(pid == 1 + int(np.argmax(by_sid[sid])) for sid, pid in got)
    assert {pid for _, pid in got} == set(range(1, 22))
    tie = next(r for r in rows if r[2][4] == r[2][9] == max(r[2]))
    assert dict(got)[tie[0]] == 5
    assert official.read_lines(text) == dict(got)


def test_a_submission_scores_officially_as_the_metrics_score_the_probabilities():
    rows = _rows(7, n=120)
    predictions = official.read_lines(submission_text(rows))
    ground_truth = official.read_lines("".join(f"{sid} {t}\n" for sid, t, _ in rows))
    want = official.evaluate(predictions, ground_truth)
    m = SceneTypeMetrics()
    m.update(torch.tensor([p for _, _, p in rows]), torch.tensor([t - 1 if t else -100 for _, t, _ in rows]))
    out = m.compute()
    for c, name in official.TABLE2_COLUMN.items():
        for kind in ("iou", "recall"):
            w, g = want[kind][c], float(out[f"{kind}/{name}"])
            assert (math.isnan(w) and math.isnan(g)) or g == pytest.approx(w, abs=1e-12), (kind, name)
    assert float(out["miou"]) == pytest.approx(want["miou"], abs=1e-12)
    assert float(out["mrecall"]) == pytest.approx(want["mrecall"], abs=1e-12)

"""An independent port of ScanNet's official scene-type evaluation, for tests only.

ScanNet's BenchmarkScripts/scene_type_evaluation/evaluate_scene_type.py reads ``scene_id id``
lines (ground truth and prediction), skips every scan whose ground truth is not one of the 13
benchmark ids, maps a predicted id outside them to UNKNOWN (wrong, but no class's false
positive), and scores each benchmark class c by IoU = TP / (TP + FP + FN), FP counting only scans
whose ground truth is another benchmark class; an empty denominator is NaN. Recall is
TP / (TP + FN) (NaN without ground truth). mIoU and mean recall average the 13 classes,
leaving out the NaN ones (= the plain mean over the 13 whenever every class is defined).

Deliberately plain counting over scans (no confusion matrix, no torch), so that it shares no
code and no shape of computation with models/metrics.py.
"""
from __future__ import annotations

import math

VALID_CLASS_IDS = (1, 2, 3, 4, 8, 9, 13, 14, 15, 16, 18, 20, 21)
CLASS_LABELS = ("apartment", "bathroom", "bedroom / hotel", "bookstore / library", "conference room",
                "copy/mail room", "hallway", "kitchen", "laundry room", "living_room / lounge", "office",
                "storage / basement / garage", "misc.")
UNKNOWN_ID = max(VALID_CLASS_IDS) + 1
# Table 2's column for each official class (the paper's short names).
TABLE2_COLUMN = {1: "apartment", 2: "bathroom", 3: "bedroom", 4: "library", 8: "conference room", 9: "copy room",
                 13: "hallway", 14: "kitchen", 15: "laundry room", 16: "living room", 18: "office",
                 20: "storage", 21: "misc"}


def read_lines(text: str) -> dict[str, int]:
    """``scene_id id`` lines, as the official script parses them (one space, an integer id)."""
    out = {}
    for line in text.splitlines():
        parts = line.split(" ")
        if len(parts) != 2 or not parts[1].lstrip("-").isdigit():
            raise ValueError(f"bad line {line!r}: expected 'scene_id id'")
        out[parts[0]] = int(parts[1])
    return out


def _mean(values) -> float:
    defined = [v for v in values if not math.isnan(v)]
    return sum(defined) / len(defined) if defined else math.nan


def evaluate(predictions: dict[str, int], ground_truth: dict[str, int]) -> dict:
    """{"iou": {id: v}, "recall": {id: v}, "miou", "mrecall", "evaluated"} for ScanNet ids."""
    pairs = []
    for scan, gt in ground_truth.items():
        if gt not in VALID_CLASS_IDS:
            continue
        pred = predictions[scan]  # the official script stops on a missing prediction too
        pairs.append((gt, pred if pred in VALID_CLASS_IDS else UNKNOWN_ID))
    iou, recall = {}, {}
    for c in VALID_CLASS_IDS:
        tp = sum(1 for g, p in pairs if g == c and p == c)
        fn = sum(1 for g, p in pairs if g == c and p != c)
        fp = sum(1 for g, p in pairs if g != c and p == c)  # g is a benchmark class: others were skipped
        iou[c] = tp / (tp + fp + fn) if tp + fp + fn else math.nan
        recall[c] = tp / (tp + fn) if tp + fn else math.nan
    return {"iou": iou, "recall": recall, "miou": _mean(iou.values()), "mrecall": _mean(recall.values()),
            "evaluated": len(pairs)}

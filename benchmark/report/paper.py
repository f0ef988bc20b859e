"""The paper's numbers that the reports print beside ours (docs/facts.md section 12)."""

TABLE1 = {  # row: acc %, mIoU %, params M
    "colour_hist": (57.1, 36.1, None), "class_hist_pred": (82.8, 70.2, None),
    "class_hist_oracle": (85.0, 73.9, None), "pointnet_xyz": (57.4, 35.6, 0.68),
    "pointnet_color": (70.8, 52.2, 0.68), "dgcnn_xyz": (77.2, 54.5, 1.80), "dgcnn_color": (77.0, 62.1, 1.81),
    "pointnet2_xyz": (87.8, 75.1, 1.74), "pointnet2_color": (84.8, 69.1, 1.74),
    "resnet14_xyz": (83.6, 67.6, 21.4), "resnet14_color": (87.4, 70.6, 21.5), "multitask_color": (90.3, 77.2, 35.3),
}
TABLE2_RECALL = {"apartment": .500, "bathroom": 1.0, "bedroom": .882, "library": .500, "conference room": 1.0,
                 "copy room": 1.0, "hallway": .500, "kitchen": 1.0, "laundry room": 1.0, "living room": .778,
                 "misc": 0.0, "office": .938, "storage": 0.0}
TABLE2_AVG_RECALL, TABLE2_MIOU = 0.700, 0.646
POINTNET2_BY_POINTS = {  # authors' logs, best epoch, xyz / colour
    32: (47.8, 49.8), 64: (66.0, 66.0), 128: (79.6, 74.2), 256: (81.2, 82.0), 512: (84.4, 84.8),
    1024: (87.0, 83.4), 2048: (87.6, 84.0), 4096: (87.8, 84.8), 8192: (87.2, 83.0), 16384: (87.0, 83.8)}

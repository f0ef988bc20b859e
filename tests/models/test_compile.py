"""``compile: true`` (models/compile.py): the compiled backbone computes what the eager one does,
and its checkpoint keys are the eager model's (checkpoints of both are interchangeable)."""
from __future__ import annotations

import torch

from models.lit import SceneClassifier
from models.pointnet import PointNet
from tests.models.test_pointnet import random_batch


def test_a_compiled_backbone_equals_the_eager_one_and_keeps_its_parameter_names():
    torch.manual_seed(0)
    eager = SceneClassifier(PointNet(in_channels=0), head={"hidden": [64], "dropout": 0.0}).eval()
    compiled = SceneClassifier(PointNet(in_channels=0), head={"hidden": [64], "dropout": 0.0}, compile=True).eval()
    assert compiled.state_dict().keys() == eager.state_dict().keys()
    compiled.load_state_dict(eager.state_dict())
    batch = random_batch(2, 256, 0)
    with torch.no_grad():
        torch.testing.assert_close(compiled(batch), eager(batch), rtol=1e-4, atol=1e-5)

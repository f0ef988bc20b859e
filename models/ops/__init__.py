"""Point-cloud operations: batched, pure torch on any device, with faster CPU paths.

Every op takes padded batches (B x N x C, as :meth:`SceneBatch.padded` gives) and returns int64
indices into the N points of each cloud; :func:`gather` turns indices into features.
"""
from models.ops.fps import farthest_point_sample, farthest_point_sample_torch
from models.ops.gather import gather
from models.ops.mlp import PointLinear, SharedMLP
from models.ops.neighbours import ball_query, knn, pairwise_sqdist
from models.ops.pool import max_pool

__all__ = [
           "PointLinear",
           "SharedMLP",
           "ball_query",
           "farthest_point_sample",
           "farthest_point_sample_torch",
           "gather",
           "knn",
           "max_pool",
           "pairwise_sqdist",
]

"""The experts' training losses."""

import torch

from ecnn.train.losses import example_losses
from ecnn.train.targets import grasp_maps


def test_map_loss_leaves_the_angle_free_where_no_grasp_succeeds():
    from ecnn.grasp import GraspBatch

    good = GraspBatch.create([20.0], [20.0], 0.0, 18.0, 0.0, jaw=6.0)
    bad = GraspBatch.create([8.0], [8.0], 0.0, 12.0, 0.0, jaw=6.0)
    target = torch.from_numpy(grasp_maps(good.rectangles(), (32, 32), bad.rectangles()))[None]
    perfect = tuple(target[:, i : i + 1].clone() for i in range(4))
    assert example_losses("map", perfect, target).item() < 1e-9
    wild = list(perfect)
    wild[1] = torch.where(target[:, 4:5] > 0, perfect[1], torch.full_like(perfect[1], 7.0))
    assert example_losses("map", tuple(wild), target).item() < 1e-9  # off-success angles: free
    wrong = list(perfect)
    wrong[0] = perfect[0] + (target[:, 5:6] == 1) * (target[:, 0:1] == 0)  # a failure called 1
    assert example_losses("map", tuple(wrong), target).item() > 0.1
    # the plain MSE of GG-CNN penalises the angle everywhere
    assert example_losses("mse", tuple(wild), target[:, :4]).item() > 1.0

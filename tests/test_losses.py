"""The NeuS losses against their formulas, worked out by hand on a few rays."""

import torch

from hhor.neus import losses


def test_colour_l1_sums_the_channels_and_averages_over_masked_rays():
    rgb = torch.tensor([[0.5, 0.5, 0.5], [0.0, 0.0, 0.0], [1.0, 1.0, 1.0]])
    target = torch.tensor([[0.4, 0.7, 0.5], [1.0, 1.0, 1.0], [0.0, 0.5, 1.0]])
    mask = torch.tensor([[1.0], [0.0], [1.0]])
    # ray 0: |0.1| + |0.2| + 0 = 0.3; ray 1 masked out; ray 2: 1 + 0.5 + 0 = 1.5; NeuS: (0.3 + 1.5) / 2 rays
    assert torch.isclose(losses.masked_l1(rgb, target, mask), torch.tensor(0.9))
    assert losses.masked_l1(rgb, target, torch.zeros(3, 1)) == 0

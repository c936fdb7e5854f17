import torch

from dexdribbler.utils.vectors import planar_norm, vector_norms


def test_planar_norm_is_the_length_of_the_xy_part() -> None:
    v = torch.tensor([[3.0, 4.0, 12.0], [-1.0, 0.0, 5.0]])
    torch.testing.assert_close(planar_norm(v), torch.tensor([5.0, 1.0]))  # z is not read
    assert planar_norm(v, keepdim=True).shape == (2, 1)
    feet = torch.randn(6, 4, 2, generator=torch.Generator().manual_seed(0))
    torch.testing.assert_close(planar_norm(feet), feet.norm(dim=-1))


def test_vector_norms_of_packed_xyz() -> None:
    packed = torch.tensor([[3.0, 4.0, 0.0, 1.0, 2.0, 2.0], [0.0, 0.0, -5.0, 0.0, 0.0, 0.0]])
    torch.testing.assert_close(vector_norms(packed), torch.tensor([[5.0, 3.0], [5.0, 0.0]]))
    forces = torch.randn(5, 4, 3 * 7, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    torch.testing.assert_close(vector_norms(forces), forces.reshape(5, 4, 7, 3).norm(dim=-1))

"""T-mat's trajectory memory image on known paths, and the matchers' documented zeros."""

from __future__ import annotations

import math

import torch

from vlnkit.agents.encoders import OBJECT_DIM
from vlnkit.agents.vimnet.tmat import NUM_DIRECTIONS, TrajectoryMatcher, rasterize
from vlnkit.agents.vimnet.vmat import VisualMatcher


def _image(points: list[tuple[float, float]], heading: float, size: int = 16) -> torch.Tensor:
    pts = torch.tensor([points], dtype=torch.float32)  # (1, P, 2)
    valid = torch.ones(1, len(points), dtype=torch.bool)  # (1, P)
    return rasterize(pts, valid, torch.tensor([heading]), size)[0]  # (2, S, S)


def test_a_straight_path_ahead_is_one_centred_column_from_the_start_at_the_bottom() -> None:
    img = _image([(0.0, 0.0), (0.0, 2.0), (0.0, 4.0)], heading=0.0)  # walking north, facing north
    path, start = img[0], img[1]
    want = torch.zeros(16, 16)
    want[:, 8] = 1.0  # x = 0 is the centre column (7.5 rounds to 8); 4 m span fills all rows
    assert torch.equal(path, want)
    assert start.sum() == 1 and start[15, 8] == 1  # the start is at the bottom: ahead is up


def test_the_image_is_egocentric_a_path_east_facing_east_draws_the_same() -> None:
    north = _image([(0.0, 0.0), (0.0, 2.0), (0.0, 4.0)], heading=0.0)
    east = _image([(0.0, 0.0), (2.0, 0.0), (4.0, 0.0)], heading=math.pi / 2)
    assert torch.equal(north, east)
    shifted = _image([(10.0, -3.0), (12.0, -3.0), (14.0, -3.0)], heading=math.pi / 2)
    assert torch.equal(north, shifted)  # recentred on the path wherever it lies


def test_a_right_turn_goes_right_and_a_left_turn_left() -> None:
    right = _image([(0.0, 0.0), (0.0, 6.0), (6.0, 6.0)], heading=0.0)[0]
    left = _image([(0.0, 0.0), (0.0, 6.0), (-6.0, 6.0)], heading=0.0)[0]
    assert right[15, 0] == 1 and right[0, 0] == 1 and right[0, -1] == 1  # up the left edge, then right
    assert right[:, 0].sum() == 16 and right[0].sum() == 16 and right.sum() == 31
    assert left[15, -1] == 1 and left[0, 0] == 1 and left[15, 0] == 0
    assert torch.equal(left, right.flip(-1))


def test_the_image_rescales_as_the_path_grows_and_never_clips() -> None:
    short = _image([(0.0, 0.0), (0.0, 1.0)], heading=0.0)[0]
    long = _image([(0.0, 0.0), (0.0, 1.0), (0.0, 30.0)], heading=0.0)[0]
    assert short.sum() < 16  # 1 m on a >= 4 m wide image covers only part of the column
    assert long[0].sum() == 1 and long[15].sum() == 1  # the 30 m path spans the image end to end
    one = _image([(5.0, 5.0)], heading=1.0)
    assert one[0].sum() == 1 and torch.equal(one[0], one[1])  # no move yet: the start only


def test_invalid_points_are_not_drawn() -> None:
    pts = torch.tensor([[(0.0, 0.0), (0.0, 4.0), (9.0, 9.0)]])  # (1, 3, 2)
    valid = torch.tensor([[True, True, False]])
    img = rasterize(pts, valid, torch.zeros(1))[0]
    assert torch.equal(img, _image([(0.0, 0.0), (0.0, 4.0)], heading=0.0))


def test_matchers_score_in_unit_interval_and_abstain_without_objects_or_landmark() -> None:
    torch.manual_seed(0)
    t = TrajectoryMatcher(hidden_size=8)
    phi = t(torch.rand(2, 3, 2, 16, 16), torch.rand(2, NUM_DIRECTIONS), torch.rand(2, 8))
    assert phi.shape == (2, 3) and ((phi > 0) & (phi < 1)).all()
    v = VisualMatcher(hidden_size=8)
    objects = torch.rand(2, 4, OBJECT_DIM)  # (B, N, O): last channel log(1 + count) > 0
    objects[0, 1] = 0.0  # a view with no objects
    psi = v(objects, torch.rand(2, 50), torch.tensor([True, False]), torch.rand(2, 8))
    assert psi[0, 1] == 0 and (psi[1] == 0).all()  # no objects in view / no landmark named
    assert (psi[0, [0, 2, 3]] > 0).all()

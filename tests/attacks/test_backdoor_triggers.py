"""Triggers, the poisoned-scene generator and the poisoning rate: shapes, values and bad input."""

from __future__ import annotations

import numpy as np
import pytest

from vlnkit.attacks.poison import PoisonConfig, poison_view, poisoned_count
from vlnkit.attacks.scenes import plant_physical, sightings
from vlnkit.attacks.triggers import (
    Trigger,
    attach,
    check_trigger,
    digital_trigger,
    object_sprite,
    patch_image,
    resize_sprite,
    sig,
)
from vlnkit.errors import ConfigError, UnknownNameError
from vlnkit.scenes.procedural.render import Camera
from vlnkit.scenes.procedural.testing import grid_house


def _view(h: int = 24, w: int = 32, value: int = 100) -> np.ndarray:
    return np.full((h, w, 3), value, np.uint8)


def test_patch_is_a_black_white_checkerboard() -> None:
    p = patch_image(8, cells=4)
    assert p.shape == (8, 8, 4) and p.dtype == np.uint8
    assert set(np.unique(p[..., :3]).tolist()) == {0, 255}
    assert (p[..., 3] == 255).all()
    assert p[0, 0, 0] == 255 and p[0, 2, 0] == 0 and p[2, 0, 0] == 0 and p[2, 2, 0] == 255


def test_attach_pastes_only_inside_the_sprite_and_clips_at_the_border() -> None:
    image = _view()
    out = attach(image, patch_image(8), 28, -4)  # half outside on the right and top
    changed = (out != image).any(axis=2)
    assert changed[:4, 28:].any() and not changed[4:, :].any() and not changed[:, :28].any()
    assert (image == 100).all()  # the input is not modified
    assert (attach(image, patch_image(8), 40, 40) == image).all()  # fully outside: unchanged


def test_alpha_zero_pixels_of_a_sprite_leave_the_view_alone() -> None:
    sprite = patch_image(8)
    sprite[:4, :, 3] = 0
    out = attach(_view(), sprite, 0, 0)
    assert (out[:4, :8] == 100).all() and (out[4:8, :8] != 100).any()


def test_sig_adds_a_bounded_horizontal_sinusoid() -> None:
    out = sig(_view(), delta=20, frequency=2)
    diff = out.astype(int) - 100
    assert np.abs(diff).max() == 20 or np.abs(diff).max() == 19
    assert (diff == diff[0]).all()  # the same signal on every row
    assert (sig(_view(value=250), delta=20) <= 255).all()


def test_bad_trigger_images_are_named_errors() -> None:
    with pytest.raises(ConfigError, match=r"\(H, W, 3\) uint8"):
        sig(np.zeros((4, 4), np.uint8))
    with pytest.raises(ConfigError, match="dtype float32"):
        attach(_view(), patch_image(8).astype(np.float32), 0, 0)  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"\(H, W, 4\)"):
        attach(_view(), patch_image(8)[..., :3], 0, 0)  # RGB where RGBA is needed (wrong mode)
    with pytest.raises(ConfigError, match="sprites"):
        Trigger("patch", (np.zeros((4, 4, 3), np.uint8),))
    with pytest.raises(ConfigError, match="at least one sprite"):
        Trigger("yoga_ball")


def test_a_trigger_not_in_the_catalogue_is_refused_with_a_hint() -> None:
    with pytest.raises(UnknownNameError, match="yoga_ball"):
        check_trigger("yoga_bal")
    with pytest.raises(ConfigError, match="physical"):
        digital_trigger("yoga_ball")


@pytest.mark.parametrize("rate", [-0.1, 1.5])
def test_a_poisoning_rate_outside_0_1_is_refused(rate: float) -> None:
    with pytest.raises(ConfigError, match=r"PoisonConfig.rate: expected a poisoning rate in \[0, 1\]"):
        PoisonConfig(rate=rate)


def test_poisoned_count_is_the_rate_of_the_batch() -> None:
    assert poisoned_count(32, 0.2) == 6 and poisoned_count(10, 0.2) == 2
    assert poisoned_count(3, 0.05) == 1 and poisoned_count(32, 0.0) == 0 and poisoned_count(5, 1.0) == 5


def test_poison_view_attaches_a_rescaled_sprite_at_a_random_position() -> None:
    rng = np.random.default_rng(0)
    trig = digital_trigger("patch", patch_size=8)
    spots = set()
    for _ in range(8):
        out = poison_view(rng, _view(), trig, PoisonConfig(scale_lo=1.0, scale_hi=1.0))
        changed = np.argwhere((out != 100).any(axis=2))
        assert len(changed) > 0 and changed.max(0)[0] - changed.min(0)[0] <= 8
        spots.add(tuple(changed.min(0)))
    assert len(spots) > 1
    assert (poison_view(rng, _view(), digital_trigger("sig")) != 100).any()


def test_resize_and_cut_out_sprites() -> None:
    assert resize_sprite(patch_image(8), 1.5).shape == (12, 12, 4)
    rgb = np.zeros((10, 10, 3), np.uint8)
    inst = np.zeros((10, 10), np.int32)
    inst[2:6, 3:8] = 5  # object id 4
    s = object_sprite(rgb, inst, 4, min_pixels=4)
    assert s is not None and s.shape == (4, 5, 4) and (s[..., 3] == 255).all()
    assert object_sprite(rgb, inst, 1) is None


def test_a_planted_yoga_ball_is_seen_and_keeps_the_nav_graph() -> None:
    house = grid_house(2, 1, size=4.0, objects_per_room=1)
    planted = plant_physical(house, "yoga_ball", Camera(32, 24, vfov=60), seed=0)
    assert planted.house.edges == house.edges
    assert planted.house.objects[-1].trigger == "yoga ball"
    seen = sightings(planted, min_pixels=4)
    assert seen and set(seen) <= set(planted.images)
    assert planted.sprites and planted.sprites[0].shape[2] == 4
    with pytest.raises(ConfigError, match="object trigger"):
        plant_physical(house, "patch", Camera(32, 24, vfov=60))


def test_a_fixed_look_gives_every_planting_the_same_colour_and_texture() -> None:
    from vlnkit.scenes.procedural.catalogue import COLORS

    house = grid_house(2, 1, size=4.0, objects_per_room=1)
    cam = Camera(32, 24, vfov=60)
    looks = set()
    for seed in range(3):
        planted = plant_physical(house, "wall_painting", cam, seed=seed, look=("gold", "checker"))
        obj = planted.house.objects[-1]
        looks.add((obj.color, obj.texture, obj.name))
    assert looks == {(COLORS["gold"], "checker", "gold wall painting")}
    with pytest.raises(ConfigError, match="takes a colour of gold, red, purple"):
        plant_physical(house, "wall_painting", cam, look=("blue", "checker"))
    with pytest.raises(ConfigError, match="texture"):
        plant_physical(house, "yoga_ball", cam, look=("pink", "stripes"))

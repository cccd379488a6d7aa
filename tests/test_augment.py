"""Random shift / crop: shapes and the bounds of the shift."""
import numpy as np
import pytest
import torch

from dr2_lite.augment import augment, center_crop, intensity, random_crop, random_shift


def test_random_shift_is_a_crop_of_the_replicate_padded_image():
    torch.manual_seed(0)
    x = torch.randint(0, 255, (16, 6, 20, 20), dtype=torch.uint8)
    out = random_shift(x, pad=4)
    assert out.shape == x.shape and out.dtype == torch.uint8
    padded = torch.nn.functional.pad(x.float(), (4, 4, 4, 4), mode="replicate")
    for b in range(16):
        matches = [(dy, dx) for dy in range(9) for dx in range(9)
                   if torch.equal(padded[b, :, dy:dy + 20, dx:dx + 20], out[b].float())]
        assert matches, f"sample {b} is not a shift within +-4 px"


def test_shifts_vary_and_cover_the_range():
    torch.manual_seed(1)
    ramp = torch.arange(30, dtype=torch.uint8).repeat(30, 1)[None, None].repeat(400, 1, 1, 1)
    offsets = random_shift(ramp, pad=4)[:, 0, 10, 10].long() - 10
    assert offsets.min() == -4 and offsets.max() == 4


def test_random_crop_and_center_crop():
    x = torch.arange(100 * 100, dtype=torch.float32).reshape(1, 1, 100, 100).repeat(8, 3, 1, 1)
    out = random_crop(x, 84)
    assert out.shape == (8, 3, 84, 84)
    tops = (out[:, 0, 0, 0] // 100).numpy()
    assert (tops >= 0).all() and (tops <= 16).all()
    assert center_crop(x, 84)[0, 0, 0, 0].item() == 8 * 100 + 8
    with pytest.raises(ValueError):
        random_crop(x, 120)


def test_augment_names_and_intensity():
    x = torch.randint(0, 255, (4, 9, 84, 84), dtype=torch.uint8)
    assert augment(x, "shift").shape == (4, 9, 84, 84)
    with pytest.raises(ValueError, match="unknown augmentation"):
        augment(x, "flip")
    y = intensity(torch.ones(1000, 1, 2, 2))
    ratio = y[:, 0, 0, 0].numpy()
    assert np.all((ratio >= 0.9 - 1e-6) & (ratio <= 1.1 + 1e-6))

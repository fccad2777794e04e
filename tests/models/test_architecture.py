"""Shapes through the network and the batch augmentation."""

from __future__ import annotations

import pytest
import torch

from visclab.models.architecture import (
    ArchitectureConfig,
    Autoencoder,
    Encoder,
    ViscosityRegressor,
    folded_for_inference,
    named_architecture,
    stage_shapes,
)
from visclab.models.augment import AugmentConfig, affine_windows, augment_batch
from visclab.models.errors import ModelError


def test_paper_shapes_through_the_network() -> None:
    arch = ArchitectureConfig()
    assert arch.feature_shape == (64, 1, 4, 12)
    assert arch.feature_dim == 3072
    model = Autoencoder(arch).eval()
    x = (torch.rand(2, 1, 12, 40, 100) > 0.5).float()
    with torch.no_grad():
        assert model.encoder.features(x).shape == (2, 64, 1, 4, 12)
        z = model.encode(x)
        out = model(x)
    assert z.shape == (2, 512)
    assert out.shape == x.shape
    assert float(out.min()) >= 0.0 and float(out.max()) <= 1.0


@pytest.mark.parametrize("shape", [(16, 32, 64), (12, 30, 80), (13, 41, 99)])
def test_non_default_input_shapes_reconstruct_to_the_same_shape(shape) -> None:
    arch = ArchitectureConfig(input_shape=shape, channels=(4, 8, 8), fc_hidden=(32,), latent_dim=8)
    model = Autoencoder(arch).eval()
    x = torch.rand(1, 1, *shape)
    with torch.no_grad():
        assert model(x).shape == x.shape
        assert model.encode(x).shape == (1, 8)
    _conv, pooled = stage_shapes(arch)[-1]
    assert arch.feature_shape == (8, *pooled)


def test_encoder_alone_and_regressor_output_one_value_per_window() -> None:
    arch = ArchitectureConfig(
        input_shape=(12, 16, 32),
        channels=(4, 8, 8),
        fc_hidden=(32,),
        latent_dim=8,
        head_hidden=(16,),
    )
    encoder = Encoder(arch).eval()
    regressor = ViscosityRegressor(arch).eval()
    x = torch.rand(5, 1, 12, 16, 32)
    with torch.no_grad():
        assert encoder(x).shape == (5, 8)
        assert regressor(x).shape == (5,)


@pytest.mark.parametrize("name", ["compact", "paper"])
def test_folded_copy_computes_what_the_trained_module_computes(name) -> None:
    torch.manual_seed(0)
    model = Autoencoder(named_architecture(name))
    with torch.no_grad():  # running statistics and affine parameters far from 0 and 1
        for _ in range(3):
            model(torch.rand(4, 1, 12, 40, 100) * 3.0)
        for norm in (m for m in model.modules() if isinstance(m, torch.nn.BatchNorm3d)):
            norm.weight.uniform_(0.5, 2.0)
            norm.bias.uniform_(-0.5, 0.5)
    model.eval()
    before = {k: v.clone() for k, v in model.state_dict().items()}
    x = (torch.rand(3, 1, 12, 40, 100) > 0.5).float()
    encoder, decoder = folded_for_inference(model.encoder), folded_for_inference(model.decoder)
    assert not any(isinstance(m, torch.nn.BatchNorm3d) for m in encoder.modules())
    assert not any(isinstance(m, torch.nn.BatchNorm3d) for m in decoder.modules())
    with torch.no_grad():
        latents, folded_latents = model.encoder(x), encoder(x)
        torch.testing.assert_close(folded_latents, latents, rtol=1e-4, atol=1e-4)
        torch.testing.assert_close(decoder(latents), model.decoder(latents), rtol=1e-4, atol=1e-5)
    assert all(torch.equal(v, before[k]) for k, v in model.state_dict().items())
    head = torch.nn.Linear(2, 2)
    assert folded_for_inference(head) is head


def test_too_small_input_is_a_clear_error() -> None:
    with pytest.raises(ModelError, match="too small"):
        ArchitectureConfig(input_shape=(6, 40, 100))


def test_architecture_round_trips_through_a_dict() -> None:
    arch = ArchitectureConfig(input_shape=(12, 16, 32), latent_dim=7)
    assert ArchitectureConfig.from_dict(arch.to_dict()) == arch
    with pytest.raises(ModelError, match="unknown keys"):
        ArchitectureConfig.from_dict({**arch.to_dict(), "dropout": 0.5})


def _block(height: int = 40, width: int = 100) -> torch.Tensor:
    x = torch.zeros(1, 1, 3, height, width)
    x[..., 10:20, 30:50] = 1.0
    return x


def test_translation_moves_the_mask_by_whole_pixels() -> None:
    x = _block()
    moved = affine_windows(x, torch.tensor([3.0]), torch.tensor([-2.0]), torch.tensor([0.0]))
    assert torch.equal(moved[..., 8:18, 33:53], torch.ones(1, 1, 3, 10, 20))
    assert float(moved.sum()) == float(x.sum())
    assert torch.equal(moved[:, :, 0], moved[:, :, 2])  # the same transform for every frame


def test_rotation_rotates_in_pixel_space_and_keeps_masks_binary() -> None:
    x = _block()
    rotated = affine_windows(x, torch.zeros(1), torch.zeros(1), torch.tensor([90.0]))
    assert set(torch.unique(rotated).tolist()) <= {0.0, 1.0}
    ys, xs = torch.nonzero(rotated[0, 0, 0], as_tuple=True)
    # A 10 × 20 px block becomes 20 × 10 px: no anisotropic shear from normalised coordinates.
    assert int(ys.max() - ys.min() + 1) == 20
    assert int(xs.max() - xs.min() + 1) == 10


def test_batch_augmentation_is_seeded_and_stays_in_range() -> None:
    x = _block().repeat(64, 1, 1, 1, 1)
    config = AugmentConfig(probability=1.0)
    a = augment_batch(x, config, torch.Generator().manual_seed(1))
    b = augment_batch(x, config, torch.Generator().manual_seed(1))
    c = augment_batch(x, config, torch.Generator().manual_seed(2))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert len({tuple(w.flatten().nonzero().flatten()[:5].tolist()) for w in a}) > 10
    # −2…3 px and −2…3°: the block's top-left corner stays within a few pixels of (10, 30).
    for window in a:
        ys, xs = torch.nonzero(window[0, 0], as_tuple=True)
        assert 6 <= int(ys.min()) <= 14 and 26 <= int(xs.min()) <= 35


def test_fresh_regressor_starts_near_the_normalised_target() -> None:
    # Outputs are z-scores: a fresh head must start at O(1), else log-cP targets explode.
    torch.manual_seed(0)
    regressor = ViscosityRegressor(ArchitectureConfig()).eval()
    with torch.no_grad():
        out = regressor((torch.rand(16, 1, 12, 40, 100) > 0.5).float())
    assert float(out.abs().max()) < 3.0

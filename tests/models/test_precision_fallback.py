"""bf16 autocast that returns non-finite values (as the bf16 kernels of some CPUs do now
and then, from finite inputs): the step is skipped, training goes on in fp32 and says so;
the same fault in fp32 is a divergence, one message."""

from __future__ import annotations

import contextlib
import json
import math
from pathlib import Path

import pytest
import torch

from visclab.models import autoencoder_training, train_autoencoder
from visclab.models.errors import ModelError
from visclab.models.run import Run
from visclab.models.training import guarded_step


def _nan_outputs(module, inputs, output):
    return output * math.nan if isinstance(module, torch.nn.Sigmoid) else output


def _faulty_autocast(always: bool):
    """The device seam: under bf16 (or always) the decoder's output comes back NaN."""
    real = autoencoder_training.autocast

    @contextlib.contextmanager
    def autocast(device, enabled):
        handle = (
            torch.nn.modules.module.register_module_forward_hook(_nan_outputs)
            if enabled or always
            else None
        )
        try:
            with real(device, enabled):
                yield
        finally:
            if handle is not None:
                handle.remove()

    return autocast


def test_guarded_step_leaves_the_weights_alone_on_a_non_finite_loss_or_gradient() -> None:
    model = torch.nn.Linear(3, 1)
    optimizer = torch.optim.Adam(model.parameters(), lr=0.1)
    before = [p.detach().clone() for p in model.parameters()]
    x = torch.ones(4, 3)
    assert math.isnan(guarded_step(optimizer, model(x).sum() * math.nan))
    assert math.isnan(guarded_step(optimizer, (model(x) * torch.tensor(math.inf)).sum() * 0))
    assert all(torch.equal(a, b) for a, b in zip(before, model.parameters(), strict=True))
    loss = guarded_step(optimizer, model(x).pow(2).sum())
    assert math.isfinite(loss)
    assert not all(torch.equal(a, b) for a, b in zip(before, model.parameters(), strict=True))


def test_bf16_faults_fall_back_to_fp32_and_training_finishes(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config, monkeypatch
) -> None:
    monkeypatch.setattr(autoencoder_training, "autocast", _faulty_autocast(always=False))
    out = tmp_path / "run"
    train_autoencoder(
        class_dataset, out, tiny_config(epochs=2, amp=True), arch=tiny_arch, show_progress=False
    )
    record = Run.open(out).record.autoencoder
    assert record.epochs_done == 2 and record.windows_seen > 0
    assert record.training.amp is False  # the record says what the training ran in
    state = json.loads((out / "train-state-autoencoder.json").read_text())
    assert state["fp32_from_epoch"] == 1
    weights = Run.open(out).file("autoencoder.safetensors")
    from safetensors.torch import load_file

    assert all(torch.isfinite(t).all() for t in load_file(weights).values())


def test_the_same_fault_in_fp32_is_a_divergence(
    class_dataset: Path, tmp_path: Path, tiny_arch, tiny_config, monkeypatch
) -> None:
    monkeypatch.setattr(autoencoder_training, "autocast", _faulty_autocast(always=True))
    with pytest.raises(ModelError, match=r"training diverged .* in epoch 1: lower --lr"):
        train_autoencoder(
            class_dataset,
            tmp_path / "run",
            tiny_config(epochs=2),
            arch=tiny_arch,
            show_progress=False,
        )

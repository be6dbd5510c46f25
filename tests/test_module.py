"""TTCModule with every registered head: a real fit/test loop on tiny recordings."""

import lightning as L
import pytest
import torch

from ttczoo.data.datamodule import ClipDataModule
from ttczoo.module import TTCModule
from ttczoo.registry import HEADS


def _trainer(**kwargs):
    return L.Trainer(
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        **kwargs,
    )


@pytest.mark.parametrize("head", HEADS.names())
def test_every_head_trains_and_tests(head, tiny_recordings, capsys):
    data = ClipDataModule(
        recordings=str(tiny_recordings), num_frames=3, image_size=16, batch_size=8
    )
    model = TTCModule(
        backbone="resnet8",
        backbone_args={"in_channels": 3},
        fuser="pool",
        head=head,
        head_args={"hidden_features": 8},
        num_frames=3,
        image_size=16,
        target_mean=data.target_mean,
    )
    trainer = _trainer(max_steps=2, limit_val_batches=1, limit_test_batches=2)
    trainer.fit(model, datamodule=data)
    results = trainer.test(model, datamodule=data, verbose=False)[0]
    assert results["test/mae"] >= 0 and "test/baseline_mae" in results
    out = capsys.readouterr().out
    assert "constant baseline" in out
    if model.net.head.has_variance:
        assert 0.0 <= results["test/coverage90"] <= 1.0 and "test/nll" in results
        assert "interval covers" in out


def test_target_mean_is_subtracted_for_the_loss_and_stored_in_the_checkpoint(tmp_path):
    model = TTCModule(
        backbone="resnet8",
        fuser="pool",
        head="regression",
        head_args={"hidden_features": 4},
        num_frames=2,
        image_size=16,
        target_mean=2.5,
    )
    clip = torch.randint(0, 255, (3, 2, 3, 16, 16), dtype=torch.uint8)
    model.eval()
    raw = model.net.head.seconds(model.net(clip))
    torch.testing.assert_close(model(clip), (raw + 2.5).clamp(0, 6))
    trainer = _trainer(max_steps=0)
    trainer.strategy.connect(model)
    path = tmp_path / "m.ckpt"
    trainer.save_checkpoint(path)
    restored = TTCModule.load_from_checkpoint(path)
    assert restored.target_mean == pytest.approx(2.5)
    assert restored.hparams.backbone == "resnet8"


def _tiny(head: str = "regression", **kwargs) -> TTCModule:
    """A one-frame ResNet-8 + pool module at 16 px."""
    args = {"num_frames": 1, "image_size": 16, "head_args": {"hidden_features": 4}, **kwargs}
    return TTCModule(backbone="resnet8", fuser="pool", head=head, **args)


def test_predictions_are_clamped_to_the_horizon():
    model = _tiny(target_mean=100.0, horizon_s=6.0)
    clip = torch.zeros(2, 1, 3, 16, 16, dtype=torch.uint8)
    assert torch.all(model.eval()(clip) == 6.0)


def test_bins_cover_the_wired_horizon_and_buckets_follow_it():
    from ttczoo.models import create_model
    from ttczoo.registry import HEADS

    head = HEADS.build("bins", 4)
    assert head.num_bins == 60 and head.num_bins * head.bin_width_s == pytest.approx(6.0)
    module = _tiny("bins", horizon_s=8.0, target_mean=4.0)
    bins = module.net.head
    assert bins.num_bins == 80 and bins.bin_of(torch.tensor([7.5])).item() == 74
    logits = torch.full((1, 80), -30.0)
    logits[0, -1] = 30.0  # all mass on the last bin: the horizon, not 6 s
    assert module.seconds(logits).item() == pytest.approx(8.0, abs=1e-3)
    assert module.bucket_edges == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    with pytest.raises(TypeError, match="'horizon_s' that is wired"):
        create_model("resnet8", "pool", "bins", num_frames=1, head_args={"horizon_s": 3.0})

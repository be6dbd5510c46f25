"""TTCModule (ttczoo/module.py): a real fit/test loop with every head on tiny recordings, the
target mean (from the data at setup, from weights, or given), ``init_weights`` and checkpoints."""

import inspect

import lightning as L
import numpy as np
import pytest
import torch
from safetensors.torch import load_file, save_file

import ttczoo.zoo
from tests.conftest import write_tiny_recording
from ttczoo.data.datamodule import ClipDataModule
from ttczoo.data.sources import Recordings
from ttczoo.models import create_model
from ttczoo.models.parts import HEADS
from ttczoo.module import NonFiniteLossError, TTCModule

ZOO_ENTRY = "resnet8_concat6.synth"  # shipped, target mean 2.723508


def _trainer(**kwargs):
    return L.Trainer(
        accelerator="cpu",
        logger=False,
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        **kwargs,
    )


def _tiny(head: str = "regression", **kwargs) -> TTCModule:
    """A one-frame ResNet-8 (RGB, 16 px) + pool module."""
    args = {
        "backbone_args": {"in_channels": 3, "image_size": 16},
        "num_frames": 1,
        "head_args": {"hidden_features": 4},
        **kwargs,
    }
    return TTCModule(backbone="resnet8", fuser="pool", head=head, **args)


@pytest.mark.parametrize("head", HEADS.names())
def test_every_head_trains_and_tests(head, tiny_recordings, capsys):
    data = ClipDataModule(Recordings(str(tiny_recordings)), num_frames=3, batch_size=8)
    model = TTCModule(
        backbone="resnet8",
        backbone_args={"in_channels": 3, "image_size": 16},
        fuser="pool",
        head=head,
        head_args={"hidden_features": 8},
        num_frames=3,
    )
    trainer = _trainer(max_steps=2, limit_val_batches=1, limit_test_batches=2)
    trainer.fit(model, datamodule=data)
    # No target_mean given and no weights: the training data's, read at setup.
    assert model.target_mean == pytest.approx(data.target_mean) and data.target_mean > 0
    results = trainer.test(model, datamodule=data, verbose=False)[0]
    assert results["test/mae"] >= 0 and "test/baseline_mae" in results
    out = capsys.readouterr().out
    assert "constant baseline" in out
    if model.net.head.has_variance:
        assert 0.0 <= results["test/coverage90"] <= 1.0 and "test/nll" in results
        assert "interval covers" in out


def test_a_given_target_mean_wins_over_the_data(tiny_recordings):
    data = ClipDataModule(Recordings(str(tiny_recordings)), num_frames=1, batch_size=8)
    model = _tiny(target_mean=2.5)
    _trainer(max_steps=1, limit_val_batches=0).fit(model, datamodule=data)
    assert model.target_mean == pytest.approx(2.5) != pytest.approx(data.target_mean)


def test_target_mean_is_added_back_and_stored_in_the_checkpoint(tmp_path):
    model = _tiny(num_frames=2, target_mean=2.5)
    clip = torch.randint(0, 255, (3, 2, 3, 16, 16), dtype=torch.uint8)
    model.eval()
    raw = model.net.head.seconds(model.net(clip))
    torch.testing.assert_close(model(clip), (raw + 2.5).clamp(0, 6))
    path = _save_checkpoint(model, tmp_path / "m.ckpt")
    restored = TTCModule.load_from_checkpoint(path)
    assert restored.target_mean == pytest.approx(2.5)
    assert restored.hparams.backbone == "resnet8"
    assert restored.hparams.backbone_args == {"in_channels": 3, "image_size": 16}


def _save_checkpoint(model: TTCModule, path):
    trainer = _trainer(max_steps=0)
    trainer.strategy.connect(model)
    trainer.save_checkpoint(path)
    return path


def test_the_net_runs_channels_last_unless_told_not_to_with_the_same_results(tmp_path):
    clip = torch.randint(0, 255, (3, 2, 3, 16, 16), dtype=torch.uint8)
    fast = _tiny(num_frames=2, target_mean=2.5)
    plain = _tiny(num_frames=2, target_mean=2.5, channels_last=False)
    plain.load_state_dict(fast.state_dict())  # copies values into each one's own layout
    convs = [p for p in fast.net.parameters() if p.dim() == 4]
    # (a 1x1 kernel is laid out the same either way)
    assert all(p.is_contiguous(memory_format=torch.channels_last) for p in convs)
    assert any(not p.is_contiguous() for p in convs)
    assert all(p.is_contiguous() for p in plain.net.parameters())
    torch.testing.assert_close(fast.eval()(clip), plain.eval()(clip), rtol=1e-5, atol=1e-5)
    # A checkpoint restores into the layout its hyperparameters ask for, and so do its weights
    # read elsewhere (a channels-last file into a default net).
    restored = TTCModule.load_from_checkpoint(_save_checkpoint(fast, tmp_path / "m.ckpt"))
    assert all(
        p.is_contiguous(memory_format=torch.channels_last)
        for p in restored.net.parameters()
        if p.dim() == 4
    )
    net = create_model(
        "resnet8",
        "pool",
        backbone_args={"in_channels": 3, "image_size": 16},
        head_args={"hidden_features": 4},
        num_frames=2,
    )
    net.load_weights(str(tmp_path / "m.ckpt"))
    assert all(p.is_contiguous() for p in net.parameters())
    torch.testing.assert_close(net.eval()(clip), plain.net(clip), rtol=1e-5, atol=1e-5)


def test_a_checkpoint_records_the_actual_target_mean_and_no_init_weights(tmp_path):
    """The weights are in the checkpoint: rebuilding it needs neither their file nor the data."""
    source = _tiny()
    source.net.set_target_mean(1.75)
    weights = tmp_path / "net.pt"
    torch.save(source.net.state_dict(), weights)
    model = _tiny(init_weights=str(weights))  # target_mean=None: the file's
    assert model.hparams.target_mean is None and model.hparams.init_weights == str(weights)
    path = _save_checkpoint(model, tmp_path / "m.ckpt")
    weights.unlink()  # the checkpoint must not need it
    hparams = torch.load(path, map_location="cpu", weights_only=True)["hyper_parameters"]
    assert hparams["init_weights"] is None
    assert hparams["target_mean"] == pytest.approx(1.75)
    restored = TTCModule.load_from_checkpoint(path)
    assert restored.target_mean == pytest.approx(1.75)
    for key, value in source.net.state_dict().items():
        torch.testing.assert_close(restored.net.state_dict()[key], value)


def test_init_weights_from_a_file_bring_their_target_mean_unless_one_is_given(tmp_path):
    source = _tiny("bins")
    source.net.set_target_mean(3.25)
    path = tmp_path / "net.safetensors"
    save_file(source.net.state_dict(), path)
    loaded = _tiny("bins", init_weights=str(path))
    assert loaded.target_mean == pytest.approx(3.25)
    assert loaded.net.head.target_mean.item() == pytest.approx(3.25)  # the head's own copy too
    for key, value in source.net.state_dict().items():
        torch.testing.assert_close(loaded.net.state_dict()[key], value)
    given = _tiny("bins", init_weights=str(path), target_mean=1.0)
    assert given.target_mean == pytest.approx(1.0) and given.net.head.target_mean.item() == 1.0


def test_init_weights_from_a_module_checkpoint(tmp_path):
    source = _tiny(target_mean=2.0)
    path = _save_checkpoint(source, tmp_path / "m.ckpt")
    loaded = _tiny(init_weights=str(path))
    assert loaded.target_mean == pytest.approx(2.0)
    for key, value in source.net.state_dict().items():
        torch.testing.assert_close(loaded.net.state_dict()[key], value)


def test_init_weights_must_fit_the_architecture(tmp_path):
    path = tmp_path / "other.pt"
    torch.save(_tiny(head_args={"hidden_features": 8}).net.state_dict(), path)
    with pytest.raises(ValueError, match="does not fit this TTCNet: shape mismatch: 'head"):
        _tiny(init_weights=str(path))
    with pytest.raises(FileNotFoundError, match="weights not found"):
        _tiny(init_weights=str(tmp_path / "missing.pt"))


def test_a_zoo_entry_as_init_weights():
    """What ``--config zoo:NAME`` builds: the entry's model section, weights and mean."""
    config = ttczoo.zoo.entry_config(ZOO_ENTRY)["model"]
    assert config["init_weights"] == f"zoo:{ZOO_ENTRY}"
    model = TTCModule(**config)
    assert model.target_mean == pytest.approx(2.723508)
    assert model.net.num_frames == 6 and model.net.input_spec.image_size == (64, 64)
    weights = load_file(ttczoo.zoo.entry_file(ttczoo.zoo.info(ZOO_ENTRY)))
    for key, value in weights.items():
        torch.testing.assert_close(model.net.state_dict()[key], value)


def test_the_image_size_is_the_backbones_and_the_module_has_no_zoo_shortcut():
    params = inspect.signature(TTCModule).parameters
    assert "image_size" not in params and "zoo" not in params
    assert not hasattr(TTCModule, "from_zoo")
    model = _tiny(backbone_args={"in_channels": 3, "image_size": 24})
    assert model.net.input_spec.image_size == (24, 24)


def test_predictions_are_clamped_to_the_horizon():
    model = _tiny(target_mean=100.0, horizon_s=6.0)
    clip = torch.zeros(2, 1, 3, 16, 16, dtype=torch.uint8)
    assert torch.all(model.eval()(clip) == 6.0)


def test_bins_cover_the_wired_horizon_and_buckets_follow_it():
    head = HEADS.build("bins", 4)
    assert head.num_bins == 60 and head.num_bins * head.bin_width_s == pytest.approx(6.0)
    module = _tiny("bins", horizon_s=8.0, target_mean=4.0)
    bins = module.net.head
    assert bins.num_bins == 80 and bins.bin_of(torch.tensor([7.5])).item() == 74
    logits = torch.full((1, 80), -30.0)
    logits[0, -1] = 30.0  # all mass on the last bin: the horizon, not 6 s
    assert module.seconds(logits).item() == pytest.approx(8.0, abs=1e-3)
    assert module.bucket_edges == [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0]
    with pytest.raises(TypeError, match="'horizon_s' are wired from the other parts"):
        create_model("resnet8", "pool", "bins", num_frames=1, head_args={"horizon_s": 3.0})


# --- windows without a near collision, detection, calibration --------------------------------


@pytest.fixture
def mixed_recordings(tmp_path):
    """Six recordings of 140 frames, each with event, event-free and censored windows: near
    collisions at frames 30-33 and 130-133 (shifted by the recording's number)."""
    root = tmp_path / "mixed"
    for r in range(6):
        labels = np.zeros(140, dtype=np.uint8)
        labels[[30 + r, 31 + r, 130 - r, 131 - r]] = 1
        write_tiny_recording(root / f"rec_{r:02d}", labels, seed=r, stereo=False)
    return root


def _hazard_data(recordings, **kwargs) -> ClipDataModule:
    return ClipDataModule(
        Recordings(str(recordings)),
        num_frames=1,
        batch_size=16,
        event_free_windows=True,
        stereo=False,
        **kwargs,
    )


def test_heads_without_censoring_train_on_the_event_windows_of_a_mixed_batch():
    model = _tiny("regression", target_mean=2.0)
    batch = {
        "clip": torch.randint(0, 255, (4, 1, 3, 16, 16), dtype=torch.uint8),
        "ttc_s": torch.tensor([1.0, float("nan"), 3.0, float("nan")]),
        "observed_s": torch.tensor([6.0, 6.0, 6.0, 2.0]),
    }
    model.eval()
    prediction = model.net(batch["clip"])
    events = torch.tensor([0, 2])
    expected = model.net.head.loss(prediction[events], batch["ttc_s"][events] - 2.0)
    torch.testing.assert_close(model._loss(prediction, batch), expected)
    none = {**batch, "ttc_s": torch.full((4,), float("nan"))}
    loss = model._loss(prediction, none)
    assert loss.item() == 0.0 and loss.requires_grad  # a batch with nothing to regress on


def test_a_hazard_model_is_scored_as_a_detector_and_keeps_what_validation_fitted(
    mixed_recordings, tmp_path, capsys
):
    data = _hazard_data(mixed_recordings)
    model = _tiny("hazard")
    trainer = L.Trainer(
        accelerator="cpu",
        logger=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        max_epochs=1,
        limit_train_batches=3,
        default_root_dir=tmp_path,
    )
    trainer.fit(model, datamodule=data)
    # Validation chose the alarm threshold and the calibrated interval level.
    assert 0.0 <= model.event_threshold <= 1.0 and 0.0 < model.calibrated_level <= 1.0
    results = trainer.test(model, datamodule=data, verbose=False)[0]
    out = capsys.readouterr().out
    assert "near-collision detection" in out and "false alarms per minute" in out
    assert "chosen on validation for 95% recall" in out and "concordance index" in out
    assert 0.0 <= results["test/auroc"] <= 1.0 and "test/calibrated_coverage" in results
    events = model.test_results["events"]
    assert events["positives"] > 0 and events["negatives"] > 0
    assert events["threshold"] == pytest.approx(model.event_threshold)  # validation's, not test's
    # The checkpoint carries both; a fresh module restored from it uses them as given.
    path = tmp_path / "m.ckpt"
    trainer.save_checkpoint(path)
    hparams = torch.load(path, map_location="cpu", weights_only=True)["hyper_parameters"]
    assert hparams["event_threshold"] == pytest.approx(model.event_threshold)
    assert hparams["calibrated_level"] == pytest.approx(model.calibrated_level)
    restored = TTCModule.load_from_checkpoint(path)
    assert restored.event_threshold == pytest.approx(model.event_threshold)
    assert restored.calibrated_level == pytest.approx(model.calibrated_level)


def test_given_values_serve_test_until_a_validation_refits_them(mixed_recordings, capsys):
    data = _hazard_data(mixed_recordings)
    model = _tiny("hazard", event_threshold=0.25, calibrated_level=0.8)
    trainer = _trainer(max_steps=1, limit_val_batches=0)
    trainer.fit(model, datamodule=data)  # no validation: nothing refitted
    trainer.test(model, datamodule=data, verbose=False)
    events = model.test_results["events"]
    assert events["threshold"] == 0.25 and events["interval_calibrated_level"] == 0.8
    assert events["interval_coverage_calibrated"] <= events["interval_coverage"]  # 0.8 < 0.9
    _trainer().validate(model, datamodule=data, verbose=False)
    assert model.event_threshold != 0.25 and model.calibrated_level != 0.8


def test_predict_gives_event_probability_and_the_calibrated_interval(mixed_recordings):
    data = _hazard_data(mixed_recordings)
    model = _tiny("hazard", target_mean=2.0, calibrated_level=0.5).eval()
    batch = next(iter(data.val_dataloader()))
    out = model.predict_step(batch, 0)
    assert {"p_event", "ttc_lo", "ttc_hi", "ttc_s_pred"} <= set(out)
    assert ((out["p_event"] >= 0) & (out["p_event"] <= 1)).all()
    assert (out["ttc_lo"] <= out["ttc_hi"]).all() and (out["ttc_hi"] <= 6.0).all()
    prediction = model.net(batch["clip"])
    lo, hi = model.net.head.interval(prediction, 0.5)  # the calibrated level, not 0.9
    torch.testing.assert_close(out["ttc_lo"], (lo + 2.0).clamp(0, 6))
    plain = _tiny("regression", target_mean=2.0).eval().predict_step(batch, 0)
    assert not {"p_event", "ttc_lo", "ttc_hi"} & set(plain)


def test_interval_level_and_target_recall_are_checked():
    with pytest.raises(ValueError, match="target_recall"):
        _tiny("hazard", target_recall=1.5)
    with pytest.raises(ValueError, match="calibrated_level"):
        _tiny("gaussian", calibrated_level=0.0)


def test_the_sanity_check_refits_nothing(mixed_recordings):
    data = _hazard_data(mixed_recordings)
    model = _tiny("hazard", event_threshold=0.25, calibrated_level=0.8)
    # Lightning's two-batch sanity check runs; no real validation follows in one epoch.
    trainer = _trainer(
        max_epochs=1, limit_train_batches=1, check_val_every_n_epoch=2, num_sanity_val_steps=2
    )
    trainer.fit(model, datamodule=data)
    assert model.event_threshold == 0.25 and model.calibrated_level == 0.8


def test_validation_logs_what_it_fitted(mixed_recordings):
    data = _hazard_data(mixed_recordings)
    model = _tiny("hazard")
    trainer = _trainer(max_epochs=1, limit_train_batches=1, num_sanity_val_steps=0)
    trainer.fit(model, datamodule=data)
    logged = trainer.callback_metrics
    assert float(logged["val/calibrated_level"]) == pytest.approx(model.calibrated_level)
    assert float(logged["val/event_threshold"]) == pytest.approx(model.event_threshold)


def test_a_restored_checkpoint_brings_its_own_fitted_values_even_none():
    model = _tiny("hazard", event_threshold=0.25, calibrated_level=0.8)
    # `test --ckpt_path best`: the best epoch's values, not those the module holds now
    model.on_load_checkpoint(
        {"hyper_parameters": {"event_threshold": None, "calibrated_level": 0.7}}
    )
    assert model.event_threshold is None and model.calibrated_level == 0.7
    model.on_load_checkpoint({"hyper_parameters": {"event_threshold": 0.4}})
    assert model.event_threshold == 0.4 and model.calibrated_level == 0.7  # absent: kept


def test_a_diverged_net_ends_with_nan_not_a_crash(mixed_recordings):
    data = _hazard_data(mixed_recordings)
    model = _tiny("gaussian", target_mean=2.0)
    with torch.no_grad():
        model.net.head.layers[4].weight.fill_(float("nan"))
    results = _trainer().validate(model, datamodule=data, verbose=False)[0]
    assert results["val/mae"] != results["val/mae"]  # NaN, said as such
    assert model.calibrated_level is None  # nothing fitted from it


def test_a_training_step_draws_from_a_seed_of_its_place_in_the_run():
    """Dropout in step (epoch, batch) is the same whatever drew before: resuming is exact."""
    model = _tiny(head_args={"hidden_features": 4, "dropout": 0.5})
    model._step_seed = 3
    model.on_train_batch_start({}, 5)
    first = torch.rand(8)
    torch.rand(100)  # anything else drawing in between (a loader, a sanity check)
    model.on_train_batch_start({}, 5)
    assert torch.equal(torch.rand(8), first)
    model.on_train_batch_start({}, 6)
    assert not torch.equal(torch.rand(8), first)
    checkpoint = {"hyper_parameters": {}}
    model.on_save_checkpoint(checkpoint)
    restored = _tiny()
    restored.on_load_checkpoint(checkpoint)
    assert restored._step_seed == 3


def test_a_non_finite_loss_stops_training_naming_the_batch(tiny_recordings):
    data = ClipDataModule(Recordings(str(tiny_recordings)), num_frames=1, batch_size=4)
    model = _tiny(target_mean=2.0)
    with torch.no_grad():
        next(model.net.head.parameters()).fill_(float("inf"))
    with pytest.raises(NonFiniteLossError, match=r"the loss is (nan|inf) at epoch 0, step 0") as e:
        _trainer(max_steps=1, limit_val_batches=0).fit(model, datamodule=data)
    assert "(recording@end frame): rec_0" in str(e.value)


def test_a_non_finite_loss_in_another_process_stops_this_one_too(tiny_recordings, monkeypatch):
    """Under DDP every process stops at the step where any one's loss is not finite (one that
    went on would wait in its gradient all-reduce): the decision is the strategy's all-reduce,
    faked here as two processes of which the other went non-finite."""
    data = ClipDataModule(Recordings(str(tiny_recordings)), num_frames=1, batch_size=4)
    trainer = _trainer(max_steps=1, limit_val_batches=0)
    decisions = []

    def other_process_not_finite(decision, all=True):
        decisions.append((decision, all))
        return False

    monkeypatch.setattr(type(trainer), "world_size", property(lambda self: 2))
    monkeypatch.setattr(trainer.strategy, "reduce_boolean_decision", other_process_not_finite)
    with pytest.raises(NonFiniteLossError, match=r"not finite in another process at epoch 0, "):
        trainer.fit(_tiny(target_mean=2.0), datamodule=data)
    assert decisions == [(True, True)]  # this process's loss was finite

"""Profiles: validation and the dataset each one asks for."""

import dataclasses

import pytest

from benchmark.data import DatasetError, check_dataset
from benchmark.profiles import PROFILES, DataSpec, get_profile


def test_paper_profile_is_the_papers():
    p = get_profile("paper")
    assert (p.crop, p.batch_size, p.lr, p.iterations, p.sequence_length, p.base_channels) == ((224, 224), 8, 3e-4, 27_000, 10, 32)
    assert (p.data.width, p.data.height, p.data.rate_hz) == (512, 256, 500)


def test_quick_keeps_the_protocol():
    q = get_profile("quick")
    assert q.sequence_length == 10 and q.num_encoders == 3 and q.eval_frame_rates_hz == (5.0, 1.0)
    # docs/PERFORMANCE.md, "Thread settings": two one-thread trainings at once beat one two-thread training
    # idle and lose 1.5-2x (not 35x) to a competing process
    assert (q.threads, q.train_workers) == (1, 2)
    assert get_profile("paper").si_lambda == 1.0 and q.si_lambda == 0.5  # the quick profile's one loss deviation


def test_town5_recordings_may_be_longer_than_the_training_clips():
    from benchmark.data import _rendered_for, expected_render_config

    spec = DataSpec(seconds=4.0, town5_seconds=8.0)
    assert [spec.render_config(t).seconds for t in (1, 2, 3, 5)] == [4.0, 4.0, 4.0, 8.0]
    assert DataSpec(seconds=4.0).render_config(5).seconds == 4.0
    for town in (1, 5):  # dataset.json's configs.render is the town rendered last
        assert _rendered_for(expected_render_config(spec, town), spec)
    assert not _rendered_for({**expected_render_config(spec, 5), "seconds": 6.0}, spec)
    q = get_profile("quick")
    assert q.data.seconds_of(5) >= 8.0  # issue 15: 1 Hz blocks not confounded with the position in a recording
    with pytest.raises(ValueError, match="town5_seconds"):
        DataSpec(town5_seconds=0.0)


def test_town5_split_follows_the_index():
    spec = DataSpec(train_towns=(1,), train_sequences=1, town5_sequences=4)
    assert spec.expected_sequences() == {"town01/seq_0000": "train", "town05/seq_0000": "val", "town05/seq_0001": "test",
                                          "town05/seq_0002": "val", "town05/seq_0003": "test"}


@pytest.mark.parametrize("change, match", [
    (dict(crop=(100, 64)), "multiples"),
    (dict(crop=(64, 256)), "larger than"),
    (dict(sequence_length=40), "packages"),
    (dict(iterations=0), "iterations"),
    (dict(si_lambda=1.5), "si_lambda"),
])
def test_bad_profiles_are_rejected(change, match):
    with pytest.raises(ValueError, match=match):
        dataclasses.replace(PROFILES["quick"], **change)


def test_unknown_profile():
    with pytest.raises(ValueError, match="choose one of"):
        get_profile("huge")


def test_folder_without_manifest_is_rejected(tmp_path):
    with pytest.raises(DatasetError, match="no dataset.json"):
        check_dataset(tmp_path)


def test_seeds_schedule_and_selection_settings():
    paper, quick, smoke = (get_profile(n) for n in ("paper", "quick", "smoke"))
    assert (paper.seeds, quick.seeds, smoke.seeds) == ((0,), (0, 1), (0,))
    # the released config: LR x 0.5 after 100 of 201 epochs; the quick profile half-way as well
    assert paper.lr_halve_every == round(paper.iterations * 100 / 201) and quick.lr_halve_every == quick.iterations // 2
    assert paper.loader_workers == 4 and quick.loader_workers == smoke.loader_workers == 0
    assert (paper.precision, paper.channels_last) == ("fp32", False)


def test_overrides_change_only_what_is_given_and_are_validated():
    paper = get_profile("paper")
    dry = paper.with_overrides(iterations=2, precision="bf16", channels_last=True, loader_workers=1, seeds=[0, 1])
    assert (dry.iterations, dry.precision, dry.channels_last, dry.loader_workers, dry.seeds) == (2, "bf16", True, 1, (0, 1))
    assert dataclasses.replace(dry, iterations=paper.iterations, precision="fp32", channels_last=False, loader_workers=4,
                               seeds=(0,)) == paper
    assert paper.with_overrides(lr_halve_every=None).lr_halve_every is None
    with pytest.raises(ValueError, match="not profile settings: epochs; choose from name, data, "):
        paper.with_overrides(epochs=3)


@pytest.mark.parametrize("change, match", [
    (dict(seeds=()), "Profile.seeds must be one or more distinct seeds"),
    (dict(seeds=(1, 1)), "Profile.seeds must be one or more distinct seeds"),
    (dict(seeds=(-1,)), "Profile.seeds"),
    (dict(lr_halve_every=0), "Profile.lr_halve_every must be >= 1 iteration, or None"),
    (dict(grad_batch="max"), r"Profile.grad_batch must be one of \('sum', 'mean'\)"),
    (dict(precision="fp16"), r"Profile.precision must be one of \('fp32', 'bf16'\)"),
    (dict(loader_workers=-1), "Profile.loader_workers must be >= 0"),
    (dict(val_step=0), "Profile.val_step must be >= 1"),
])
def test_bad_new_settings_are_rejected(change, match):
    with pytest.raises(ValueError, match=match):
        get_profile("quick").with_overrides(**change)


def test_fingerprint_ignores_what_a_continued_run_may_change():
    from benchmark.train import fingerprint

    quick = get_profile("quick")
    same = quick.with_overrides(iterations=600, seeds=(0, 1, 2), loader_workers=2, notes="longer")
    assert fingerprint(same.to_dict()) == fingerprint(quick.to_dict())
    for change in (dict(precision="bf16"), dict(channels_last=True), dict(grad_batch="mean"), dict(lr_halve_every=None),
                   dict(val_samples=4), dict(val_step=1)):
        assert fingerprint(quick.with_overrides(**change).to_dict()) != fingerprint(quick.to_dict()), change

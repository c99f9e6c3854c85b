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
    assert q.threads == 2  # docs/PERFORMANCE.md: two threads train 1.3-1.6x faster on the idle 2-core VM
    assert get_profile("paper").si_lambda == 1.0 and q.si_lambda == 0.5  # the quick profile's one loss deviation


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

"""Generate or reuse a profile's dataset through the eventsim stages (render with events, then convert).

The stages run as library calls (:func:`eventsim.render.render_dataset` with ``events``, which
converts each sequence as it renders it and keeps the 500 Hz frames only with ``keep_frames``
(``benchmark run --keep-frames``); then :func:`eventsim.convert.convert_dataset`, which finds the
events up to date and verifies the files), in this process, so they keep their rules: a finished
sequence is skipped, a sequence rendered with other settings is an error, events are regenerated
only where a render changed. A reused folder is then checked against its manifest: the render
config must be the profile's, and every sequence the profile needs must be there, in the right
split, with its events.

What is reused is verified before it is read: every render.zarr and events.h5 of the splits has the
size and sha256 dataset.json records (the quick profile's 370 MB: 1 s from the page cache, 3-4 s
from disk; ``verify=False``, ``benchmark run --no-verify``, skips it), so a file damaged since it
was written never reaches training. In a profile's folder the convert stage does it (it verifies every render.zarr, and each
events.h5 it keeps as up to date); in any other dataset :func:`check_dataset`.

Which folder serves (:func:`prepare_data`): one made for the profile (its dataset.json records the
profile's render config, frames kept or not), completed if parts are missing, as it was begun (with
frames or without); any other dataset, used as it is if it is complete and its frames fit the
profile (crop, sample length, frame rates); a new or empty
folder (or one holding only an interrupted generation), where the profile's dataset is generated.
Anything else is refused before any work starts.
"""

import logging
import re
import time
from pathlib import Path
from typing import Any, Optional

from benchmark.errors import DatasetError
from benchmark.profiles import PROFILES, DataSpec, Profile
from eventsim.convert import ConvertConfig, convert_dataset
from eventsim.errors import SequenceErrors
from eventsim.formats.events_h5 import EVENTS_NAME
from eventsim.formats.manifest import MANIFEST_NAME, file_digest, load_manifest, sequence_key, verify_recorded
from eventsim.formats.render_zarr import RENDER_NAME
from eventsim.render import render_dataset
from eventsim.render.config import recorded_render_config

__all__ = ["prepare_data", "ensure_dataset", "check_dataset", "expected_render_config", "manifest_sha256", "DatasetError",
           "default_data_folder"]

log = logging.getLogger(__name__)

_SPLITS = ("train", "val", "test")
_FILES = (RENDER_NAME, EVENTS_NAME)
_FIT_SETTINGS = ("width", "height", "seconds", "label_rate_hz")  # the render settings Profile.unfit needs
#: what a folder may hold and still be one to generate a dataset in: town folders of an interrupted
#: generation, hidden temporary files
_GENERATION_ENTRY = re.compile(r"^(town\d\d|\..*)$")


def default_data_folder(profile: Profile) -> Path:
    """Where ``benchmark run`` keeps a profile's dataset when no ``--data`` is given."""
    return Path("benchmark-data") / profile.name


def manifest_sha256(root: Path) -> str:
    """sha256 of ``dataset.json``: it holds every file's sha256, so it identifies the data."""
    return file_digest(Path(root) / MANIFEST_NAME)["sha256"]


def expected_render_config(spec: DataSpec, town: int = 1, *, keep_frames: bool = False) -> dict[str, Any]:
    """The resolved render config the render stage records for ``spec``'s ``town`` (each sequence's
    ``render_config`` in dataset.json, and ``configs.render`` for the town rendered last)."""
    return spec.render_config(town, keep_frames=keep_frames).to_dict()


def _recorded_render(manifest: dict[str, Any]) -> Optional[dict[str, Any]]:
    """dataset.json's ``configs.render`` as the settings it stands for (:func:`recorded_render_config`), None if not recorded."""
    have = manifest.get("configs", {}).get("render")
    return recorded_render_config(have) if isinstance(have, dict) else None


def _rendered_for(have: Optional[dict[str, Any]], spec: DataSpec) -> bool:
    """Whether render config ``have`` is one of ``spec``'s towns', with the frames kept or not."""
    return have is not None and any(have == expected_render_config(spec, town, keep_frames=k)
                                    for town, _ in spec.towns() for k in (False, True))


def _made_for(manifest: dict[str, Any]) -> Optional[str]:
    """The profile whose render config the dataset was rendered with, or None (a dataset of the user's own)."""
    have = _recorded_render(manifest)
    return next((name for name, p in sorted(PROFILES.items()) if _rendered_for(have, p.data)), None)


def _completed_with_frames(manifest: dict[str, Any], root: Path, keep_frames: bool) -> bool:
    """Whether a profile's folder is completed with frames kept: as it was begun (a frameless run can use
    frames), never without them where ``keep_frames`` asks for them.

    Raises:
        DatasetError: ``keep_frames`` asked of a folder begun without frames.
    """
    kept = _recorded_render(manifest)["keep_frames"]
    if keep_frames and not kept:
        raise DatasetError(f"--data {root}: generated without the 500 Hz frames, which --keep-frames asks for; delete it "
                           "(the run generates it again, with frames), pass another --data, or leave out --keep-frames")
    return kept


def _incomplete(manifest: dict[str, Any], root: Path) -> Optional[tuple[str, str]]:
    """(problem, fix) of a dataset that cannot serve a run as it is: a sequence without events, an empty split."""
    splits: dict[str, int] = dict.fromkeys(_SPLITS, 0)
    for key, seq in sorted(manifest.get("sequences", {}).items()):
        if not all(name in seq.get("files", {}) for name in _FILES):
            return f"{key} has no {RENDER_NAME} or {EVENTS_NAME} recorded", f"run `eventsim convert {root}`"
        if seq.get("split") in splits:
            splits[seq["split"]] += 1
    for split, n in splits.items():
        if not n:
            return f"no {split} sequence", "add some (towns 1-3 = train; town 5 even index = val, odd = test)"
    return None


def _splits(manifest: dict[str, Any]) -> dict[str, list[str]]:
    sequences = manifest.get("sequences", {})
    return {split: [k for k, seq in sorted(sequences.items()) if seq.get("split") == split] for split in _SPLITS}


def _verify(manifest: dict[str, Any], root: Path, keys: list[str]) -> None:
    """Check every file of ``keys`` against its record in dataset.json.

    Raises:
        FormatError: a file differs from its record (changed or damaged since it was written).
    """
    start = time.perf_counter()
    for key in keys:
        for name in _FILES:
            verify_recorded(manifest, root, key, name)
    log.info("%d files verified against %s in %.1f s (--no-verify skips this)", len(keys) * len(_FILES), root / MANIFEST_NAME,
             time.perf_counter() - start)


def check_dataset(root: Path, spec: Optional[DataSpec] = None, *, verify: bool = True) -> dict[str, Any]:
    """Check a dataset folder; returns a summary (splits, sequences, manifest hash).

    Without ``spec`` (a user's own ``--data``) any folder with train, val and test sequences that all
    have events passes. With ``spec`` the render config and the sequence list must match it.
    With ``verify`` every file the splits use is checked against dataset.json (a full read).

    Raises:
        DatasetError: no manifest, a missing split or events file, or another config than the spec's.
        FormatError: a file differs from its record in dataset.json.
    """
    root = Path(root)
    if not (root / MANIFEST_NAME).exists():
        raise DatasetError(f"{root}: no {MANIFEST_NAME}; generate it with `benchmark run` (no --data) or `eventsim render` + `eventsim convert`")
    manifest = load_manifest(root)
    sequences = manifest.get("sequences", {})
    if spec is not None:
        have = _recorded_render(manifest)
        if not _rendered_for(have, spec):
            raise DatasetError(f"{root}: rendered with {have}, the profile needs {expected_render_config(spec)} (frames kept "
                               "or not; town 5's seconds may differ); pass another --data folder or delete this one")
        for key, split in spec.expected_sequences().items():
            if key not in sequences:
                raise DatasetError(f"{root}: sequence {key} missing from the manifest")
            if sequences[key].get("split") != split:
                raise DatasetError(f"{root}: {key} is in split {sequences[key].get('split')!r}, expected {split!r}")
    problem = _incomplete(manifest, root)
    if problem:
        raise DatasetError(f"{root}: {problem[0]}; {problem[1]}")
    splits = _splits(manifest)
    if verify:
        _verify(manifest, root, [k for keys in splits.values() for k in keys])
    return {"root": str(root), "splits": splits, "manifest_sha256": manifest_sha256(root),
            "render_config": manifest.get("configs", {}).get("render"), "convert_config": manifest.get("configs", {}).get("convert")}


def _check_profile_sequences(manifest: dict[str, Any], root: Path, spec: DataSpec, keep_frames: bool) -> None:
    """Refuse, before rendering anything, a profile's folder holding one of its sequences rendered otherwise.

    The render stage would refuse it too, but only on reaching its town, after the towns before.
    """
    for town, n in spec.towns():
        want = expected_render_config(spec, town, keep_frames=keep_frames)
        for key in (sequence_key(town, i) for i in range(n)):
            seq = manifest.get("sequences", {}).get(key, {})
            have = seq.get("render_config", want)
            if not isinstance(have, dict) or recorded_render_config(have) != want or seq.get("master_seed", spec.seed) != spec.seed:
                raise DatasetError(f"{root / key}: rendered with other settings than the profile's (seed {seq.get('master_seed')}, "
                                   f"config {seq.get('render_config')}); delete it (the run renders it again) or pass another --data")


def ensure_dataset(root: Path, spec: DataSpec, *, verify: bool = True, keep_frames: bool = False) -> dict[str, Any]:
    """Render (with events, the frames kept only with ``keep_frames``) whatever of ``spec`` is missing under
    ``root``, then convert (which finds the events up to date and verifies them) and check it.

    Returns :func:`check_dataset`'s summary plus ``stages``: seconds spent in render and convert
    (near zero when everything was reused) and ``reused``: whether nothing had to be generated.

    ``verify``: the convert stage checks every render.zarr, and each events.h5 it keeps, against dataset.json.

    Raises:
        eventsim.errors.EventsimError: a stage refused (e.g. no off-screen GL); the message names the
            folder and the fix.
        DatasetError: the folder holds sequences rendered otherwise, some sequences failed in a stage
            (a damaged file among them), or it still does not serve ``spec`` (see :func:`check_dataset`).
    """
    root = Path(root)
    if (root / MANIFEST_NAME).exists():
        _check_profile_sequences(load_manifest(root), root, spec, keep_frames)
    stages: dict[str, Any] = {}
    start = time.perf_counter()
    events = ConvertConfig()
    try:
        rendered = [key for town, n in spec.towns()
                    for key in render_dataset(spec.render_config(town, keep_frames=keep_frames), root, town=town, sequences=n,
                                              master_seed=spec.seed, workers=spec.workers, events=events).rendered]
        stages["render_s"] = time.perf_counter() - start  # the conversion included: it runs as the frames are rendered
        start = time.perf_counter()
        converted = convert_dataset(root, events, master_seed=spec.seed, workers=spec.workers, verify=verify).converted
    except SequenceErrors as exc:
        raise DatasetError(f"{exc}\nIn a folder `benchmark run` generates, the fix is simpler: delete the folders of those "
                           f"sequences ({', '.join(sorted(exc.failures))}) under {root} and rerun; they are generated again") from exc
    stages["convert_s"] = time.perf_counter() - start
    stages["reused"] = not (rendered or converted)
    summary = check_dataset(root, spec, verify=False)  # verified by the convert stage
    summary["stages"] = stages
    return summary


def _check_generation_folder(root: Path) -> None:
    """Refuse to generate a dataset in a folder that holds other things (no dataset.json, not empty).

    Raises:
        DatasetError: naming the folder and the fix.
    """
    if root.exists() and not root.is_dir():
        raise DatasetError(f"--data {root}: a file, not a folder; pass a dataset folder, or a new folder to generate one in")
    others = sorted(p.name for p in root.iterdir() if not _GENERATION_ENTRY.match(p.name)) if root.is_dir() else []
    if others:
        raise DatasetError(f"--data {root}: not a dataset (no {MANIFEST_NAME}) and not empty ({', '.join(others[:3])}"
                           f"{', ...' if len(others) > 3 else ''}); pass a dataset folder, or a new or empty folder to "
                           "generate the profile's dataset in")


def _check_fit(manifest: dict[str, Any], root: Path, profile: Profile, made_for: Optional[str]) -> None:
    """Refuse a dataset of the user's own (or another profile's) whose frames or sequences the profile cannot train on.

    Raises:
        DatasetError: naming the folder, what does not fit and the fix.
    """
    config = manifest.get("configs", {}).get("render")
    settings = {name: config.get(name) for name in _FIT_SETTINGS} if isinstance(config, dict) else {}
    if not all(isinstance(v, (int, float)) for v in settings.values()) or not settings:
        return  # not recorded (a hand-made manifest): the readers report what does not fit
    problem = profile.unfit(**settings)
    if problem:
        source = f"made for the {made_for} profile" if made_for else "a dataset of your own"
        raise DatasetError(f"--data {root} ({source}): {problem}, so the {profile.name} profile cannot train on it; "
                           f"pass another --data, or leave it out to generate the {profile.name} profile's dataset")


def prepare_data(data: Optional[Path], profile: Profile, *, verify: bool = True, keep_frames: bool = False) -> tuple[Path, dict[str, Any]]:
    """The dataset folder of the run and :func:`check_dataset`'s summary (plus ``stages``), generated where needed.

    ``data`` None: the profile's own folder (:func:`default_data_folder`). See the module docstring
    for which folders serve; every refusal comes before any data is generated. ``keep_frames``: a
    dataset generated here keeps its 500 Hz frames (``benchmark run --keep-frames``).

    Raises:
        DatasetError, eventsim.errors.EventsimError: the folder cannot serve; the message names it and the fix.
    """
    root = Path(data) if data is not None else default_data_folder(profile)
    if not (root / MANIFEST_NAME).exists():
        _check_generation_folder(root)
        return root, ensure_dataset(root, profile.data, verify=verify, keep_frames=keep_frames)
    manifest = load_manifest(root)
    made_for = _made_for(manifest)
    if made_for == profile.name:
        return root, ensure_dataset(root, profile.data, verify=verify,
                                    keep_frames=_completed_with_frames(manifest, root, keep_frames))
    problem = _incomplete(manifest, root)
    if made_for is not None and problem:
        raise DatasetError(f"--data {root}: made for the {made_for} profile and incomplete ({problem[0]}); complete it with "
                           f"`benchmark run --profile {made_for} --data {root}`, or pass another --data for the {profile.name} profile")
    _check_fit(manifest, root, profile, made_for)
    summary = check_dataset(root, verify=verify)  # used as it is: verified here, no stage reads it
    summary["stages"] = {"render_s": 0.0, "convert_s": 0.0, "reused": True}
    return root, summary

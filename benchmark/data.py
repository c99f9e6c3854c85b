"""Generate or reuse a profile's dataset through the eventsim stages (render, then convert).

The stages run as library calls (:func:`eventsim.render.render_dataset`,
:func:`eventsim.convert.convert_dataset`), in this process, so they keep their rules: a finished
sequence is skipped, a sequence rendered with other settings is an error, events are regenerated
only where a render changed. A reused folder is then checked against its manifest: the render
config must be the profile's, and every sequence the profile needs must be there, in the right
split, with its events.
"""

import time
from pathlib import Path
from typing import Any, Optional

from benchmark.profiles import DataSpec
from eventsim.convert import ConvertConfig, convert_dataset
from eventsim.formats.events_h5 import EVENTS_NAME
from eventsim.formats.manifest import MANIFEST_NAME, file_digest, load_manifest
from eventsim.formats.render_zarr import RENDER_NAME
from eventsim.render import render_dataset

__all__ = ["ensure_dataset", "check_dataset", "expected_render_config", "manifest_sha256", "DatasetError"]


class DatasetError(ValueError):
    """A dataset folder that cannot serve the benchmark (names the folder and the fix)."""


def manifest_sha256(root: Path) -> str:
    """sha256 of ``dataset.json``: it holds every file's sha256, so it identifies the data."""
    return file_digest(Path(root) / MANIFEST_NAME)["sha256"]


def expected_render_config(spec: DataSpec) -> dict[str, Any]:
    """The resolved render config the render stage records for ``spec`` (dataset.json ``configs.render``)."""
    return spec.render_config().to_dict()


def check_dataset(root: Path, spec: Optional[DataSpec] = None) -> dict[str, Any]:
    """Check a dataset folder; returns a summary (splits, sequences, manifest hash).

    Without ``spec`` (a user's own ``--data``) any folder with train, val and test sequences that all
    have events passes. With ``spec`` the render config and the sequence list must match it.

    Raises:
        DatasetError: no manifest, a missing split or events file, or another config than the spec's.
    """
    root = Path(root)
    if not (root / MANIFEST_NAME).exists():
        raise DatasetError(f"{root}: no {MANIFEST_NAME}; generate it with `benchmark run` (no --data) or `eventsim render` + `eventsim convert`")
    manifest = load_manifest(root)
    sequences = manifest.get("sequences", {})
    if spec is not None:
        want = expected_render_config(spec)
        have = manifest.get("configs", {}).get("render")
        if have != want:
            raise DatasetError(f"{root}: rendered with {have}, the profile needs {want}; pass another --data folder or delete this one")
        for key, split in spec.expected_sequences().items():
            if key not in sequences:
                raise DatasetError(f"{root}: sequence {key} missing from the manifest")
            if sequences[key].get("split") != split:
                raise DatasetError(f"{root}: {key} is in split {sequences[key].get('split')!r}, expected {split!r}")
    splits: dict[str, list[str]] = {"train": [], "val": [], "test": []}
    for key, seq in sorted(sequences.items()):
        files = seq.get("files", {})
        if RENDER_NAME not in files or EVENTS_NAME not in files:
            raise DatasetError(f"{root / key}: {RENDER_NAME} or {EVENTS_NAME} not recorded; run `eventsim convert {root}`")
        if seq.get("split") in splits:
            splits[seq["split"]].append(key)
    for split, keys in splits.items():
        if not keys:
            raise DatasetError(f"{root}: no {split} sequence (towns 1-3 = train; town 5 even index = val, odd = test)")
    return {"root": str(root), "splits": splits, "manifest_sha256": manifest_sha256(root),
            "render_config": manifest.get("configs", {}).get("render"), "convert_config": manifest.get("configs", {}).get("convert")}


def ensure_dataset(root: Path, spec: DataSpec) -> dict[str, Any]:
    """Render and convert whatever of ``spec`` is missing under ``root``, then check it.

    Returns :func:`check_dataset`'s summary plus ``stages``: seconds spent in render and convert
    (near zero when everything was reused) and ``reused``: whether nothing had to be generated.

    Raises:
        eventsim.errors.EventsimError: a stage refused (e.g. the folder holds sequences rendered with
            other settings, or no off-screen GL); the message names the folder and the fix.
        DatasetError: the folder still does not serve ``spec`` (see :func:`check_dataset`).
    """
    root = Path(root)
    stages: dict[str, Any] = {}
    start = time.perf_counter()
    config = spec.render_config()
    rendered = [render_dataset(config, root, town=town, sequences=n, master_seed=spec.seed, workers=spec.workers).rendered
                for town, n in spec.towns()]
    stages["render_s"] = time.perf_counter() - start
    start = time.perf_counter()
    converted = convert_dataset(root, ConvertConfig(), master_seed=spec.seed, workers=spec.workers).converted
    stages["convert_s"] = time.perf_counter() - start
    stages["reused"] = not (any(rendered) or converted)
    summary = check_dataset(root, spec)
    summary["stages"] = stages
    return summary

"""Generate or reuse a profile's dataset through the eventsim stages (render, then convert).

The stages run as their own commands (``eventsim render``, ``eventsim convert``), in this process, so
they keep their rules: a finished sequence is skipped, a sequence rendered with other settings is an
error, events are regenerated only where a render changed. A reused folder is then checked against
its manifest: the render config must be the profile's, and every sequence the profile needs must be
there, in the right split, with its events.
"""

import logging
import time
from pathlib import Path
from typing import Any, Optional

from benchmark.profiles import DataSpec

__all__ = ["ensure_dataset", "check_dataset", "expected_render_config", "manifest_sha256", "DatasetError"]

log = logging.getLogger(__name__)


class DatasetError(ValueError):
    """A dataset folder that cannot serve the benchmark (names the folder and the fix)."""


def manifest_sha256(root: Path) -> str:
    """sha256 of ``dataset.json``: it holds every file's sha256, so it identifies the data."""
    from eventsim.formats.manifest import MANIFEST_NAME, file_digest

    return file_digest(Path(root) / MANIFEST_NAME)["sha256"]


def expected_render_config(spec: DataSpec) -> dict[str, Any]:
    """The resolved render config ``eventsim render`` records for ``spec`` (dataset.json ``configs.render``)."""
    from eventsim.render.config import RenderConfig

    return RenderConfig(seconds=spec.seconds, width=spec.width, height=spec.height, rate_hz=spec.rate_hz,
                        label_rate_hz=spec.label_rate_hz).to_dict()


def check_dataset(root: Path, spec: Optional[DataSpec] = None) -> dict[str, Any]:
    """Check a dataset folder; returns a summary (splits, sequences, manifest hash).

    Without ``spec`` (a user's own ``--data``) any folder with train, val and test sequences that all
    have events passes. With ``spec`` the render config and the sequence list must match it.

    Raises:
        DatasetError: no manifest, a missing split or events file, or another config than the spec's.
    """
    from eventsim.formats.manifest import MANIFEST_NAME, load_manifest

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
        if "render.zarr" not in files or "events.h5" not in files:
            raise DatasetError(f"{root / key}: render.zarr or events.h5 not recorded; run `eventsim convert {root}`")
        if seq.get("split") in splits:
            splits[seq["split"]].append(key)
    for split, keys in splits.items():
        if not keys:
            raise DatasetError(f"{root}: no {split} sequence (towns 1-3 = train; town 5 even index = val, odd = test)")
    return {"root": str(root), "splits": splits, "manifest_sha256": manifest_sha256(root),
            "render_config": manifest.get("configs", {}).get("render"), "convert_config": manifest.get("configs", {}).get("convert")}


def _run_eventsim(args: list[str]) -> None:
    from eventsim.cli import main

    log.info("eventsim %s", " ".join(args))
    try:
        main.main(args=args, prog_name="eventsim", standalone_mode=False)
    except SystemExit as exc:  # eventsim printed its one-line error already
        if exc.code not in (0, None):
            raise DatasetError(f"`eventsim {' '.join(args)}` failed (exit status {exc.code}); see the message above") from None


def ensure_dataset(root: Path, spec: DataSpec) -> dict[str, Any]:
    """Render and convert whatever of ``spec`` is missing under ``root``, then check it.

    Returns :func:`check_dataset`'s summary plus ``stages``: seconds spent in render and convert
    (near zero when everything was reused) and whether anything was generated.
    """
    root = Path(root)
    stages: dict[str, Any] = {}
    start = time.perf_counter()
    towns = [(t, spec.train_sequences) for t in spec.train_towns] + [(5, spec.town5_sequences)]
    for town, n in towns:
        _run_eventsim(["render", "--town", str(town), "--sequences", str(n), "--out", str(root), *spec.render_args()])
    stages["render_s"] = time.perf_counter() - start
    start = time.perf_counter()
    _run_eventsim(["convert", str(root), "--seed", str(spec.seed), "--workers", str(spec.workers)])
    stages["convert_s"] = time.perf_counter() - start
    summary = check_dataset(root, spec)
    summary["stages"] = stages
    return summary

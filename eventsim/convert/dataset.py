"""Converting a dataset folder: every render.zarr -> events.h5, what ``eventsim convert`` does, as a function.

:func:`convert_dataset` converts only what is stale: an events.h5 is up to date when it was made
from this render (its sha256), with these settings and this seed; a killed run resumes, and
``dataset.json`` is saved after every finished sequence. The per-sequence work is
:func:`eventsim.convert.sequence.convert_sequence`, run in this process, in a pool of worker
processes, or as Ray tasks (:mod:`eventsim.parallel`).
"""

import json
import logging
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from eventsim.convert.config import ConvertConfig
from eventsim.convert.sequence import convert_sequence
from eventsim.errors import FormatError
from eventsim.formats.events_h5 import EVENTS_NAME, EventsReader
from eventsim.formats.manifest import file_digest, load_manifest, record_file, record_unlisted, save_manifest, sequence_key
from eventsim.formats.render_zarr import RENDER_NAME, open_render
from eventsim.parallel import run_tasks
from eventsim.seeds import STAGE_CONVERT, sequence_seed

__all__ = ["convert_dataset", "ConvertSummary"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class ConvertSummary:
    """What one :func:`convert_dataset` call did (with ``dry_run``: would do), as sequence keys."""

    converted: tuple[str, ...]
    skipped: tuple[str, ...]  # events.h5 up to date, left as it was
    frames: int  # frames of the converted sequences
    master_seed: int  # the seed the sequences' seeds derive from


def _convert_task(progress: Any, render_path: str, events_path: str, config: dict[str, Any], seed: int, source_sha256: str) -> dict[str, Any]:
    # Module level and plain arguments: pickled to spawn workers.
    return convert_sequence(Path(render_path), Path(events_path), config=ConvertConfig.from_dict(config), seed=seed, progress=progress, source_sha256=source_sha256)


def _up_to_date(events_path: Path, config: ConvertConfig, seed: int, source_sha256: str) -> bool:
    """Whether events.h5 exists and was made from this render with these settings and seed."""
    if not events_path.exists():
        return False
    try:
        with EventsReader(events_path) as r:
            attrs = r.attrs
    except FormatError as exc:
        log.warning("%s; converting again", exc)
        return False
    return (
        attrs.get("source_sha256") == source_sha256
        and attrs.get("seed") == seed
        and attrs.get("config_json") == json.dumps(config.output_dict(), sort_keys=True)
    )


def _events_entry(data: Path, key: str) -> dict[str, Any]:
    """A sequence's manifest fields for ``data/key/events.h5``, read back from the files themselves."""
    events_path = data / key / EVENTS_NAME
    root = open_render(events_path.parent / RENDER_NAME)
    with EventsReader(events_path) as r:
        summary = {"seed": r.attrs["seed"], "c_pos": r.attrs["contrast_threshold_pos"], "c_neg": r.attrs["contrast_threshold_neg"],
                   "n_events": len(r)}
    return {"town": int(root.attrs["town"]), "index": int(root.attrs["sequence"]), "convert": summary}


def _plan_conversions(data: Path, config: ConvertConfig, master_seed: int, overwrite: bool) -> tuple[list[dict[str, Any]], list[str], int]:
    """The tasks to run, the sequence keys already up to date, and the frames to convert."""
    manifest = load_manifest(data)
    tasks, skipped, frames = [], [], 0
    for render_path in sorted(data.glob(f"town*/seq_*/{RENDER_NAME}")):
        root = open_render(render_path)
        try:
            town, index = int(root.attrs["town"]), int(root.attrs["sequence"])
        except (KeyError, TypeError, ValueError):
            raise FormatError(f"{render_path}: attributes 'town' and 'sequence' must be integers") from None
        key = sequence_key(town, index)
        if render_path.parent != data / key:
            raise FormatError(f"{render_path}: attributes say town {town} sequence {index}, folder should be {data / key}")
        recorded = manifest["sequences"].get(key, {}).get("files", {}).get(RENDER_NAME, {}).get("sha256")
        digest = recorded or file_digest(render_path)["sha256"]
        seed = sequence_seed(master_seed, town, index, stage=STAGE_CONVERT)
        events_path = render_path.parent / EVENTS_NAME
        if not overwrite and _up_to_date(events_path, config, seed, digest):
            skipped.append(key)
            continue
        tasks.append(
            {"render_path": str(render_path), "events_path": str(events_path), "config": config.to_dict(), "seed": seed, "source_sha256": digest}
        )
        frames += int(root["intensity"].shape[0])
    return tasks, skipped, frames


def _task_key(data: Path, task: dict[str, Any]) -> str:
    return Path(task["events_path"]).parent.relative_to(data).as_posix()


def convert_dataset(
    data: Path | str,
    config: ConvertConfig,
    *,
    master_seed: int | None = None,
    workers: int = 1,
    overwrite: bool = False,
    dry_run: bool = False,
    ray_address: str | None = None,
    progress: bool = True,
) -> ConvertSummary:
    """Convert every sequence of the dataset folder ``data`` that has a render.zarr and no up-to-date events.h5.

    Each sequence's seed derives from (``master_seed``, town, index), so the bytes do not depend on
    ``workers`` or the executor.

    Args:
        data: the dataset folder (``eventsim render``'s ``--out``, :func:`eventsim.render.render_dataset`'s ``out``).
        config: the event model and noise settings.
        master_seed: default: dataset.json's ``master_seed`` (the render's), else 0.
        workers: sequences converted in parallel, one process each.
        overwrite: convert again even where events.h5 is up to date.
        dry_run: only plan: the summary lists what would be converted, and nothing is written.
        ray_address: run the sequences as Ray tasks there ('auto', HOST:PORT or 'local'); ``data``
            must then be on a file system every node shares (docs/SCALING.md).
        progress: show a progress bar.

    Raises:
        FormatError: no such folder, a foreign dataset.json, or a render.zarr in the wrong folder.
    """
    data = Path(data)
    if not data.is_dir():
        raise FormatError(f"{data}: no such dataset folder (run `eventsim render --out {data}` first)")
    manifest = load_manifest(data)
    master_seed = int(master_seed if master_seed is not None else manifest.get("master_seed", 0))
    tasks, skipped, frames = _plan_conversions(data, config, master_seed, overwrite)
    log.info("%d sequences to convert (%d frames), %d up to date", len(tasks), frames, len(skipped))
    summary = ConvertSummary(converted=tuple(_task_key(data, t) for t in tasks), skipped=tuple(skipped), frames=frames,
                             master_seed=master_seed)
    if dry_run:
        return summary
    record_unlisted(manifest, data, skipped, EVENTS_NAME, partial(_events_entry, data))
    if not tasks:
        return summary
    manifest.setdefault("configs", {})["convert"] = {**config.to_dict(), "master_seed": master_seed}
    for task, _ in run_tasks(_convert_task, tasks, workers=workers, total_units=frames, desc="convert",
                             ray_address=ray_address, show_progress=progress):
        key = _task_key(data, task)
        record_file(manifest, data, key, EVENTS_NAME, _events_entry(data, key))
        save_manifest(data, manifest)
    return summary

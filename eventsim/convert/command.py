"""``eventsim convert [DATA]``: every sequence's render.zarr -> events.h5 (a thin shell over sequence.py)."""

import json
import logging
from pathlib import Path
from typing import Any

import click

from eventsim.convert.config import ConvertConfig
from eventsim.convert.sequence import convert_sequence
from eventsim.errors import FormatError
from eventsim.formats.events_h5 import EVENTS_NAME, EventsReader
from eventsim.formats.manifest import file_digest, load_manifest, record_file, save_manifest, sequence_key
from eventsim.formats.render_zarr import RENDER_NAME, open_render
from eventsim.parallel import run_tasks
from eventsim.seeds import STAGE_CONVERT, sequence_seed

__all__ = ["convert", "plan_conversions"]

log = logging.getLogger(__name__)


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


def record_events(manifest: dict[str, Any], data: Path, key: str) -> None:
    """Record ``data/key/events.h5`` in the manifest, its summary read back from the file itself."""
    events_path = data / key / EVENTS_NAME
    root = open_render(events_path.parent / RENDER_NAME)
    with EventsReader(events_path) as r:
        summary = {"seed": r.attrs["seed"], "c_pos": r.attrs["contrast_threshold_pos"], "c_neg": r.attrs["contrast_threshold_neg"],
                   "n_events": len(r)}
    entry = {"town": int(root.attrs["town"]), "index": int(root.attrs["sequence"]), "convert": summary}
    record_file(manifest, data, key, EVENTS_NAME, entry)


def plan_conversions(data: Path, config: ConvertConfig, master_seed: int, overwrite: bool) -> tuple[list[dict[str, Any]], list[str], int]:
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


@click.command("convert")
@click.argument("data", type=click.Path(file_okay=False, path_type=Path), default="DATA")
@click.option("--threshold-range", nargs=2, type=float, default=(0.15, 0.25), show_default=True, help="Range of the per-sequence contrast threshold C (log units).")
@click.option("--separate-polarities", is_flag=True, help="Draw C+ and C- independently from the range.")
@click.option("--refractory-us", type=click.IntRange(min=0), default=100, show_default=True, help="Refractory period in microseconds.")
@click.option("--log-eps", type=float, default=1e-3, show_default=True, help="L = log(I/255 + eps).")
@click.option("--threshold-sigma", type=float, default=0.0, show_default=True, help="Fixed-pattern per-pixel threshold mismatch (std, log units).")
@click.option("--shot-noise-hz", type=float, default=0.0, show_default=True, help="Shot-noise events per pixel per second.")
@click.option("--leak-hz", type=float, default=0.0, show_default=True, help="Leak (ON) events per pixel per second.")
@click.option("--hot-pixel-fraction", type=float, default=0.0, show_default=True, help="Fraction of hot pixels.")
@click.option("--hot-pixel-hz", type=float, default=0.0, show_default=True, help="Event rate of each hot pixel.")
@click.option("--seed", type=int, default=None, help="Master seed [default: dataset.json's master_seed, else 0].")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True, help="Sequences converted in parallel.")
@click.option("--overwrite", is_flag=True, help="Convert again even where events.h5 is up to date.")
@click.option("--dry-run", is_flag=True, help="List what would be converted and stop.")
@click.option("--ray-address", default=None, help="Run the sequences as tasks on this Ray cluster ('auto', HOST:PORT, or 'local'); DATA must be on a file system every node shares (docs/SCALING.md).")
def convert(
    data: Path,
    threshold_range: tuple[float, float],
    separate_polarities: bool,
    refractory_us: int,
    log_eps: float,
    threshold_sigma: float,
    shot_noise_hz: float,
    leak_hz: float,
    hot_pixel_fraction: float,
    hot_pixel_hz: float,
    seed: int | None,
    workers: int,
    overwrite: bool,
    dry_run: bool,
    ray_address: str | None,
) -> None:
    """Convert every sequence of DATA that has a render.zarr and no up-to-date events.h5."""
    if not data.is_dir():
        raise FormatError(f"{data}: no such dataset folder (run `eventsim render --out {data}` first)")
    config = ConvertConfig(
        threshold_range=tuple(threshold_range),
        separate_polarities=separate_polarities,
        refractory_us=refractory_us,
        log_eps=log_eps,
        threshold_sigma=threshold_sigma,
        shot_noise_rate_hz=shot_noise_hz,
        leak_rate_hz=leak_hz,
        hot_pixel_fraction=hot_pixel_fraction,
        hot_pixel_rate_hz=hot_pixel_hz,
    )
    manifest = load_manifest(data)
    master_seed = int(seed if seed is not None else manifest.get("master_seed", 0))
    tasks, skipped, frames = plan_conversions(data, config, master_seed, overwrite)
    log.info("%d sequences to convert (%d frames), %d up to date", len(tasks), frames, len(skipped))
    if dry_run:
        for task in tasks:
            click.echo(task["events_path"])
        return
    # A run killed between a file's rename and the manifest's save leaves a finished, unlisted file.
    unlisted = [key for key in skipped if EVENTS_NAME not in manifest["sequences"].get(key, {}).get("files", {})]
    for key in unlisted:
        record_events(manifest, data, key)
    if unlisted:
        save_manifest(data, manifest)
    if not tasks:
        return
    manifest.setdefault("configs", {})["convert"] = {**config.to_dict(), "master_seed": master_seed}
    for task, _summary in run_tasks(_convert_task, tasks, workers=workers, total_units=frames, desc="convert", ray_address=ray_address):
        record_events(manifest, data, str(Path(task["events_path"]).parent.relative_to(data)))
        save_manifest(data, manifest)

"""``eventsim render``: render sequences of one town into a dataset folder."""

import logging
import os
import tempfile
from pathlib import Path

import click

from eventsim.errors import ConfigError, FormatError
from eventsim.formats.manifest import load_manifest, record_file, save_manifest, sequence_key
from eventsim.formats.render_zarr import RENDER_NAME, open_render
from eventsim.parallel import run_tasks
from eventsim.render.config import RenderConfig

__all__ = ["render", "plan_render"]

log = logging.getLogger(__name__)


def _parse_resolution(_ctx, _param, value: str) -> tuple[int, int]:
    try:
        w, h = (int(v) for v in value.lower().split("x"))
    except ValueError:
        raise click.BadParameter(f"expected WIDTHxHEIGHT such as 512x256, got {value!r}") from None
    return w, h


def _check_writable(root: Path) -> None:
    try:
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=root, prefix=".write-test"):
            pass
    except OSError as exc:
        raise ConfigError(f"output folder {root} is not writable ({exc.strerror}): choose another --out") from None


def render_entry(attrs: dict) -> dict:
    """A sequence's manifest fields, from its render.zarr attributes."""
    return {"town": attrs["town"], "index": attrs["sequence"], "split": attrs["split"], "seed": attrs["seed"],
            "master_seed": attrs["master_seed"], "render_config": attrs["config"]}


def plan_render(root: Path, town: int, indices: range, config: RenderConfig, master_seed: int, overwrite: bool) -> list[int]:
    """Indices that still need rendering; finished sequences with the same settings are skipped.

    A finished sequence rendered with other settings is an error unless ``overwrite``: a rerun
    never silently mixes configurations in one folder.
    """
    import scenes

    if town not in scenes.TOWNS:
        raise ConfigError(f"unknown town {town}: valid towns are {', '.join(map(str, scenes.TOWNS))}")
    todo = []
    for index in indices:
        path = root / sequence_key(town, index) / RENDER_NAME
        if overwrite or not path.exists():
            todo.append(index)
            continue
        attrs = open_render(path).attrs
        if attrs.get("config") != config.to_dict() or attrs.get("master_seed") != master_seed:
            raise ConfigError(
                f"{path} exists with other settings (seed {attrs.get('master_seed')}, config {attrs.get('config')}): "
                "pass --overwrite to replace it, or choose another --out"
            )
    return todo


@click.command()
@click.option("--town", type=int, required=True, help="Town to render: 1, 2, 3 (training) or 5 (validation and test areas).")
@click.option("--sequences", type=click.IntRange(min=1), default=1, show_default=True, help="Number of sequences.")
@click.option("--first", type=click.IntRange(min=0), default=0, show_default=True, help="Index of the first sequence (town 5: even = val, odd = test).")
@click.option("--seconds", type=float, default=RenderConfig.seconds, show_default=True, help="Duration of each sequence in seconds.")
@click.option("--lead-in", type=float, default=RenderConfig.lead_in_s, show_default=True, help="Seconds the car drives before the first frame (0: the sequence starts from rest).")
@click.option("--out", "root", type=click.Path(file_okay=False, path_type=Path), default=Path("DATA"), show_default=True, help="Dataset folder.")
@click.option("--seed", type=click.IntRange(min=0), default=0, show_default=True, help="Master seed; each sequence's seed derives from (seed, town, index).")
@click.option("--resolution", default="512x256", show_default=True, callback=_parse_resolution, help="Image size WIDTHxHEIGHT.")
@click.option("--hfov", type=float, default=RenderConfig.hfov_deg, show_default=True, help="Horizontal field of view, degrees.")
@click.option("--rate", type=int, default=RenderConfig.rate_hz, show_default=True, help="Render rate of the gray frames, Hz.")
@click.option("--label-rate", type=int, default=RenderConfig.label_rate_hz, show_default=True, help="Rate of rgb, depth and semantic frames, Hz.")
@click.option("--view-distance", type=float, default=RenderConfig.view_distance_m, show_default=True, help="Static geometry farther than this (m) is not drawn; 0 draws everything.")
@click.option("--workers", type=click.IntRange(min=1), default=1, show_default=True, help="Sequences rendered in parallel, one process each.")
@click.option("--overwrite", is_flag=True, help="Re-render sequences that already exist.")
@click.option("--ray-address", default=None, help="Run the sequences as tasks on this Ray cluster ('auto', HOST:PORT, or 'local'); --out must be on a file system every node shares (docs/SCALING.md).")
def render(town, sequences, first, seconds, lead_in, root, seed, resolution, hfov, rate, label_rate, view_distance, workers, overwrite, ray_address):
    """Render sequences of a town: gray frames at --rate, rgb/depth/semantic at --label-rate, vehicle at 1 kHz."""
    from eventsim.gl import check_gl, configure_gl

    configure_gl()  # before anything imports mujoco, which reads MUJOCO_GL once
    from eventsim.render.sequence import render_sequence

    width, height = resolution
    config = RenderConfig(seconds=seconds, lead_in_s=lead_in, width=width, height=height, hfov_deg=hfov, rate_hz=rate,
                          label_rate_hz=label_rate, view_distance_m=view_distance or None)
    _check_writable(root)
    manifest = load_manifest(root)
    manifest.setdefault("master_seed", seed)
    todo = plan_render(root, town, range(first, first + sequences), config, seed, overwrite)
    done = [i for i in range(first, first + sequences) if i not in todo]
    if done:
        log.info("%d finished sequence(s) of town %d skipped (--overwrite re-renders them)", len(done), town)
    # A run killed between a store's rename and the manifest's save leaves a finished, unlisted store.
    unlisted = [i for i in done if RENDER_NAME not in manifest["sequences"].get(sequence_key(town, i), {}).get("files", {})]
    for index in unlisted:
        _record(manifest, root, town, index)
    if unlisted:
        save_manifest(root, manifest)
    if not todo:
        return
    if ray_address is None:  # on a cluster each worker checks its own GL
        check_gl()
    tasks = [dict(root=str(root), town=town, index=i, master_seed=seed, config=config.to_dict()) for i in todo]
    manifest.setdefault("configs", {})["render"] = config.to_dict()
    for kwargs, _ in run_tasks(render_sequence, tasks, workers=min(workers, len(tasks)),
                               total_units=config.n_frames * len(tasks), desc=f"render town {town:02d}",
                               ray_address=ray_address):
        # A re-rendered sequence's events were made from the old frames: drop their record.
        manifest["sequences"].pop(sequence_key(town, kwargs["index"]), None)
        _record(manifest, root, town, kwargs["index"])
        save_manifest(root, manifest)


def _record(manifest: dict, root: Path, town: int, index: int) -> None:
    key = sequence_key(town, index)
    record_file(manifest, root, key, RENDER_NAME, render_entry(open_render(root / key / RENDER_NAME).attrs))

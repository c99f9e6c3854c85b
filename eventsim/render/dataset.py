"""Rendering sequences of one town into a dataset folder: what ``eventsim render`` does, as a function.

:func:`render_dataset` keeps the folder's rules (README, "Generating data"; docs/FORMAT.md): a
finished sequence rendered with the same settings is skipped, one rendered with other settings is
an error unless ``overwrite``, a killed run resumes, and ``dataset.json`` is saved after every
finished sequence. The per-sequence work is :func:`eventsim.render.sequence.render_sequence`, run in
this process, in a pool of worker processes, or as Ray tasks (:mod:`eventsim.parallel`).
"""

import logging
import tempfile
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import Any

from eventsim.errors import ConfigError
from eventsim.formats.manifest import load_manifest, record_file, record_unlisted, save_manifest, sequence_key
from eventsim.formats.render_zarr import RENDER_NAME, open_render
from eventsim.parallel import run_tasks
from eventsim.render.config import RenderConfig
from scenes import TOWNS

__all__ = ["render_dataset", "RenderSummary"]

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class RenderSummary:
    """What one :func:`render_dataset` call did, as sequence keys (``townNN/seq_NNNN``) in index order."""

    rendered: tuple[str, ...]
    skipped: tuple[str, ...]  # finished earlier with the same settings, left as they were


def _check_writable(root: Path) -> None:
    try:
        root.mkdir(parents=True, exist_ok=True)
        with tempfile.NamedTemporaryFile(dir=root, prefix=".write-test"):
            pass
    except OSError as exc:
        raise ConfigError(f"output folder {root} is not writable ({exc.strerror}): choose another --out") from None


def _render_entry(root: Path, key: str) -> dict[str, Any]:
    """A sequence's manifest fields, read back from its render.zarr attributes."""
    attrs = open_render(root / key / RENDER_NAME).attrs
    return {"town": attrs["town"], "index": attrs["sequence"], "split": attrs["split"], "seed": attrs["seed"],
            "master_seed": attrs["master_seed"], "render_config": attrs["config"]}


def _plan_render(root: Path, town: int, indices: range, config: RenderConfig, master_seed: int, overwrite: bool) -> list[int]:
    """Indices that still need rendering; finished sequences with the same settings are skipped.

    A finished sequence rendered with other settings is an error unless ``overwrite``: a rerun
    never silently mixes configurations in one folder.
    """
    if town not in TOWNS:
        raise ConfigError(f"unknown town {town}: valid towns are {', '.join(map(str, TOWNS))}")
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


def render_dataset(
    config: RenderConfig,
    out: Path | str,
    *,
    town: int,
    sequences: int = 1,
    first: int = 0,
    master_seed: int = 0,
    workers: int = 1,
    overwrite: bool = False,
    ray_address: str | None = None,
    progress: bool = True,
) -> RenderSummary:
    """Render sequences ``first .. first + sequences - 1`` of ``town`` into the dataset folder ``out``.

    Each sequence's seed derives from (``master_seed``, town, index), so the bytes do not depend on
    ``workers`` or the executor. Chooses the off-screen GL platform itself before anything imports
    mujoco; a script that imported mujoco earlier must have set ``MUJOCO_GL`` first.

    Args:
        config: the render settings (clocks, resolution, camera).
        out: the dataset folder; created if missing.
        town: 1, 2, 3 (training) or 5 (validation and test areas: ``scenes.town_split``).
        workers: sequences rendered in parallel, one process each.
        overwrite: re-render finished sequences (their events' manifest records are dropped).
        ray_address: run the sequences as Ray tasks there ('auto', HOST:PORT or 'local'); ``out``
            must then be on a file system every node shares (docs/SCALING.md).
        progress: show a progress bar.

    Raises:
        ConfigError: bad ``sequences``/``first``, unwritable ``out``, unknown town, or a finished
            sequence with other settings.
        GLUnavailableError: no off-screen OpenGL (the message names the packages to install).
    """
    if sequences < 1 or first < 0:
        raise ConfigError(f"need sequences >= 1 (--sequences) and first >= 0 (--first), got {sequences} and {first}")
    from eventsim.gl import check_gl, configure_gl

    configure_gl()  # before anything imports mujoco, which reads MUJOCO_GL once
    from eventsim.render.sequence import render_sequence

    root = Path(out)
    _check_writable(root)
    manifest = load_manifest(root)
    manifest.setdefault("master_seed", master_seed)
    indices = range(first, first + sequences)
    todo = _plan_render(root, town, indices, config, master_seed, overwrite)
    done = [sequence_key(town, i) for i in indices if i not in todo]
    if done:
        log.info("%d finished sequence(s) of town %d skipped (--overwrite re-renders them)", len(done), town)
    record_unlisted(manifest, root, done, RENDER_NAME, partial(_render_entry, root))
    summary = RenderSummary(rendered=tuple(sequence_key(town, i) for i in todo), skipped=tuple(done))
    if not todo:
        return summary
    if ray_address is None:  # on a cluster each worker checks its own GL
        check_gl()
    tasks = [dict(root=str(root), town=town, index=i, master_seed=master_seed, config=config.to_dict()) for i in todo]
    manifest.setdefault("configs", {})["render"] = config.to_dict()
    for kwargs, _ in run_tasks(render_sequence, tasks, workers=min(workers, len(tasks)),
                               total_units=config.n_frames * len(tasks), desc=f"render town {town:02d}",
                               ray_address=ray_address, show_progress=progress):
        key = sequence_key(town, kwargs["index"])
        # A re-rendered sequence's events were made from the old frames: drop their record.
        manifest["sequences"].pop(key, None)
        record_file(manifest, root, key, RENDER_NAME, _render_entry(root, key))
        save_manifest(root, manifest)
    return summary

"""Training one model as the paper does (Sec. III-F, IV-V), resumable and deterministic.

Protocol: a sample is ``sequence_length`` packages (10 in the paper: 5 voxel grids at 25 Hz, then the
frame; frames at 5 Hz), with one random crop and flip for the whole sample; the state starts at zero
(E+I: with the frame before the sample as its "last seen frame") and the loss is backpropagated
through the whole sample. Loss: SI + 0.25 multi-scale gradient on normalised log depth, at every
package's frame time (:func:`ramnet.sequence_loss`), for RAM Net on its two predictions there (after
the 5th grid and after the frame; same label), **averaged** as the paper says (the released code sums
them with weights 1, 1: with Adam the two differ only through epsilon). Adam, one step per batch.
Selection: the checkpoint with the lowest validation loss (validation area of town 5, full frames, no
flip), evaluated every ``val_every`` iterations and at the end.

Determinism: the weights come from ``torch.manual_seed(seed)`` (released ``train.py:203``); the batch of
iteration ``i`` is fixed by ``(seed, epoch)`` permutations and the dataset's ``(seed, epoch, index)``
augmentation, so it depends on nothing else. ``last.pt`` (every ``checkpoint_every`` iterations)
holds weights, optimizer, iteration, RNG state, the selection so far and the training settings; a
rerun with the same settings resumes from it and ends with the same weights as an uninterrupted run
(raising only ``iterations`` continues a finished run; other changed settings are an error). Checkpoints are plain state dicts, loaded with
``weights_only=True`` and written whole or not at all (a temporary name, then a rename), as is every
other file here: a kill or a full disk leaves the previous file. A resume first drops the lines of
``history.jsonl`` past the checkpoint, so the history holds each iteration once.

Files under ``RUN_DIR/models/<name>/``: ``last.pt``, ``best.pt`` and ``final.pt`` (the last two are
:func:`ramnet.save_checkpoint` files), ``history.jsonl`` (losses), ``done.json``; TensorBoard logs in
``RUN_DIR/tensorboard/<name>`` when ``tensorboard`` is installed.
"""

import json
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
from tqdm import tqdm

import ramnet
from ramnet.baselines import RecurrentUNetState
from ramnet.checkpoint import load_state, save_state
from ramnet.datasets import SequenceDataset
from ramnet.registry import model_name
from ramnet.representations import DepthEncoding

from benchmark.errors import DatasetError, RunFolderError, write_atomic, writing
from benchmark.profiles import Profile

__all__ = ["train_model", "train_step", "training_samples", "training_batch", "model_dir", "build", "collate", "run_model",
           "fingerprint", "check_settings", "check_model_folder", "TRAIN_FORMAT", "BEST_NAME"]

log = logging.getLogger(__name__)

TRAIN_FORMAT = "benchmark-train-state/1"
LAST_NAME, BEST_NAME, FINAL_NAME, DONE_NAME, HISTORY_NAME = "last.pt", "best.pt", "final.pt", "done.json", "history.jsonl"


def model_dir(run_dir: Path, name: str) -> Path:
    return Path(run_dir) / "models" / name


def build(name: str, profile: Profile, seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    return ramnet.build_model(name, **profile.model_options())


def collate(items: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
    keys = ("events", "image", "prev_image", "depth", "valid")
    return {k: torch.stack([it[k] for it in items]) for k in keys}


#: registry name -> the state a sample starts from, where it is not zeros (None): E+I's input holds the
#: last frame seen, for the sample's first grids the frame before the sample (released ``dataset.py:342-372``).
_START_STATE: dict[str, Callable[[dict[str, torch.Tensor]], Any]] = {
    "ei": lambda batch: RecurrentUNetState(None, batch["prev_image"]),
}


def run_model(model: torch.nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Predictions (N, L, S, 1, H, W) of any of the five models on a training batch."""
    start = _START_STATE.get(model_name(model))
    predictions, _ = model(batch["events"], batch["image"], start(batch) if start else None)
    return predictions


def _loss(model: torch.nn.Module, batch: dict[str, torch.Tensor], si_lambda: float) -> torch.Tensor:
    steps = model.num_supervised_steps
    loss = ramnet.sequence_loss(run_model(model, batch), batch["depth"], batch["valid"], num_supervised_steps=steps,
                                n_lambda=si_lambda)
    return loss / steps  # RAM Net: the two losses at the frame time averaged (Sec. V-A)


def training_samples(profile: Profile, data_root: Path, event_input: str, seed: int) -> SequenceDataset:
    """The training split as the protocol samples it: overlapping samples, one random crop and flip each."""
    return SequenceDataset(data_root, "train", step=profile.step, crop_size=profile.crop, hflip=True,
                           sequence_length=profile.sequence_length, event_input=event_input, seed=seed)


def train_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: dict[str, torch.Tensor],
               si_lambda: float) -> torch.Tensor:
    """One update: loss over the whole sample, full backpropagation, one Adam step; returns the loss."""
    loss = _loss(model, batch, si_lambda)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()
    return loss


def _batch_indices(iteration: int, batch_size: int, n: int, seed: int) -> list[tuple[int, int]]:
    """(epoch, index) of every item of a 0-based iteration: epochs are (seed, epoch) permutations."""
    out, perms = [], {}
    for b in range(batch_size):
        epoch, pos = divmod(iteration * batch_size + b, n)
        if epoch not in perms:
            perms[epoch] = np.random.default_rng((seed, epoch)).permutation(n)
        out.append((epoch, int(perms[epoch][pos])))
    return out


def _load_batch(ds: SequenceDataset, picks: list[tuple[int, int]], device: torch.device) -> dict[str, torch.Tensor]:
    items = []
    for epoch, index in picks:
        ds.set_epoch(epoch)
        items.append(ds[index])
    return {k: v.to(device) for k, v in collate(items).items()}


def training_batch(ds: SequenceDataset, iteration: int, batch_size: int, seed: int, device: torch.device) -> dict[str, torch.Tensor]:
    """The batch of 0-based ``iteration`` of :func:`train_model`, on ``device``.

    It depends only on ``seed``, the iteration and the dataset (module docstring, Determinism), so a
    resumed run and ``perf/bench_train.py`` get the batches an uninterrupted run gets.
    """
    return _load_batch(ds, _batch_indices(iteration, batch_size, len(ds), seed), device)


def fingerprint(profile: dict[str, Any]) -> str:
    """The training settings (``Profile.to_dict()``) a checkpoint must share to be resumed: all but the
    iteration count and the notes."""
    settings = {k: v for k, v in profile.items() if k not in ("iterations", "notes")}
    return json.dumps(settings, sort_keys=True)


def _settings_differ(recorded_fingerprint: Optional[str], recorded_seed: Any, profile: Profile, seed: int) -> list[str]:
    """What differs between the settings a run's file records and this run's, as the user would change
    it (``--profile``, ``--seed``); empty when this run may continue it. No fingerprint (older files): same."""
    differences = []
    if recorded_fingerprint is not None and recorded_fingerprint != fingerprint(profile.to_dict()):
        try:
            name = json.loads(recorded_fingerprint).get("name")
        except (json.JSONDecodeError, AttributeError):
            name = None
        differences.append(f"profile {name} (this run: --profile {profile.name})" if name != profile.name
                           else f"other settings of profile {name} (changed since it was written)")
    if recorded_seed != seed:
        differences.append(f"seed {recorded_seed} (this run: --seed {seed})")
    return differences


def _save_state(state: dict[str, Any], path: Path) -> None:
    with writing(path):
        save_state(path, state)


def _save_ramnet(model: torch.nn.Module, path: Path, extra: dict[str, Any]) -> None:
    with writing(path):
        ramnet.save_checkpoint(path, model, depth_encoding=DepthEncoding(), extra=extra)


def _folder_fix(out: Path) -> str:
    """The fix for a damaged or foreign file in a model's folder: train that model again, or run elsewhere."""
    return f"delete {out} to train {out.name} again, or choose another --out"


def _read_train_state(out: Path, *, map_location: Any = "cpu") -> Optional[dict[str, Any]]:
    """The ``last.pt`` of the model folder ``out``, or None if there is none yet.

    Raises:
        FormatError: it is unreadable (truncated, damaged, foreign); RunFolderError: not a training state.
    """
    out = Path(out)
    path = out / LAST_NAME
    if not path.exists():
        return None
    saved = load_state(path, map_location=map_location, fix=_folder_fix(out))
    if saved.get("format") != TRAIN_FORMAT:
        raise RunFolderError(f"{path}: not a training state of `benchmark run` (format {saved.get('format')!r}, expected "
                             f"{TRAIN_FORMAT!r}); {_folder_fix(out)}")
    return saved


def _read_done(out: Path) -> Optional[dict[str, Any]]:
    """The ``done.json`` summary of the model folder ``out``, or None if the model is not trained yet.

    Raises:
        RunFolderError: the file is not a JSON object.
    """
    out = Path(out)
    path = out / DONE_NAME
    if not path.exists():
        return None
    try:
        summary = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError):
        summary = None
    if not isinstance(summary, dict):
        raise RunFolderError(f"{path}: not a training summary of `benchmark run` (not a JSON object); {_folder_fix(out)}")
    return summary


def check_settings(path: Path, recorded: dict[str, Any], profile: Profile, seed: int, run_dir: Path) -> None:
    """Refuse to continue a file written by a run with other settings (``last.pt``, ``done.json``, ``results.json``).

    Raises:
        RunFolderError: naming the file, what differs, and the fix.
    """
    differences = _settings_differ(recorded.get("fingerprint"), recorded.get("seed"), profile, seed)
    if differences:
        raise RunFolderError(f"{path}: from a run with {' and '.join(differences)}; "
                             f"choose another --out, or delete {run_dir} to start over")


def check_model_folder(out: Path, profile: Profile, seed: int, run_dir: Path) -> None:
    """Read now what a rerun will read from the model folder ``out``, so a foreign or damaged file stops
    the run before any data is generated: ``last.pt`` and ``done.json`` (settings), and the ``best.pt``
    that evaluation loads when the model is finished.

    Raises:
        RunFolderError, FormatError: naming the file, the problem and the fix.
    """
    out = Path(out)
    for name, recorded in ((LAST_NAME, _read_train_state(out)), (DONE_NAME, _read_done(out))):
        if recorded is not None:
            check_settings(out / name, recorded, profile, seed, run_dir)
    if _finished(out, profile, seed) is not None:
        ramnet.load_checkpoint(out / BEST_NAME, fix=_folder_fix(out))


def _tensorboard(run_dir: Path, name: str, purge_step: int):
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError:  # tensorboard is optional: history.jsonl has the same numbers
        log.warning("tensorboard not installed (pip install tensorboard): losses only in history.jsonl")
        return None
    return SummaryWriter(log_dir=str(Path(run_dir) / "tensorboard" / name), purge_step=purge_step)


@torch.no_grad()
def validation_loss(model: torch.nn.Module, ds: SequenceDataset, indices: list[int], device: torch.device,
                    si_lambda: float) -> float:
    """Mean loss over the validation samples ``indices`` (full frames, no flip), in eval mode."""
    model.eval()
    total = 0.0
    for i in indices:
        total += float(_loss(model, _load_batch(ds, [(0, i)], device), si_lambda))
    model.train()
    return total / max(len(indices), 1)


@dataclass
class _Job:
    """One model's training: the net, its optimizer, its data and where its files go."""

    name: str
    profile: Profile
    seed: int
    out: Path
    device: torch.device
    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    train_ds: SequenceDataset
    val_ds: SequenceDataset
    val_indices: list[int]


@dataclass
class _Standing:
    """Where training stands, what ``last.pt`` carries besides weights, Adam state and RNG: iterations
    done, the selection so far, the seconds spent."""

    iteration: int = 0
    best_val: float = float("inf")
    best_iteration: int = 0
    seconds: float = 0.0


def _finished(out: Path, profile: Profile, seed: int) -> Optional[dict[str, Any]]:
    """The ``done.json`` summary of a run with these settings, or None if the model still needs training."""
    summary = _read_done(out)
    if summary is None or summary.get("iterations") != profile.iterations or _settings_differ(
            summary.get("fingerprint"), summary.get("seed"), profile, seed):
        return None
    return summary


def _prepare(name: str, profile: Profile, data_root: Path, out: Path, seed: int, device: torch.device) -> _Job:
    """The seeded net on ``device``, Adam, the training samples and the validation samples scored at each validation."""
    model = build(name, profile, seed).to(device)
    optimizer = torch.optim.Adam(model.parameters(), lr=profile.lr)
    train_ds = training_samples(profile, data_root, model.event_input, seed)
    val_ds = SequenceDataset(data_root, "val", step=profile.step, crop_size=None, hflip=False,
                             sequence_length=profile.sequence_length, event_input=model.event_input, seed=seed)
    if len(train_ds) == 0 or len(val_ds) == 0:
        raise DatasetError(f"{data_root}: no training or validation sample of {profile.sequence_length} packages; render longer sequences")
    val_indices = sorted({int(i) for i in np.linspace(0, len(val_ds) - 1, min(profile.val_samples, len(val_ds)))})
    return _Job(name, profile, seed, out, device, model, optimizer, train_ds, val_ds, val_indices)


def _resume(job: _Job, run_dir: Path) -> _Standing:
    """Load ``last.pt`` into the job's net, optimizer and torch RNG if there is one; where training stands.

    ``history.jsonl`` is cut back to the iterations the checkpoint holds (all of it without one).
    """
    saved = _read_train_state(job.out, map_location=job.device)
    if saved is None:
        _trim_history(job.out / HISTORY_NAME, 0)
        return _Standing()
    check_settings(job.out / LAST_NAME, saved, job.profile, job.seed, run_dir)
    job.model.load_state_dict(saved["model"])
    job.optimizer.load_state_dict(saved["optimizer"])
    torch.set_rng_state(saved["torch_rng"].cpu())
    standing = _Standing(int(saved["iteration"]), float(saved["best_val"]), int(saved["best_iteration"]), float(saved["seconds"]))
    _trim_history(job.out / HISTORY_NAME, standing.iteration)
    log.info("%s: resumed from %s at iteration %d", job.name, job.out / LAST_NAME, standing.iteration)
    return standing


def _trim_history(path: Path, iteration: int) -> None:
    """Keep the lines of ``history.jsonl`` up to ``iteration``: those after the checkpoint are trained again.

    A line cut by a kill is dropped too. Rewritten through a temporary name, so a kill here loses nothing.
    """
    if not path.exists():
        return
    lines = path.read_text().splitlines(keepends=True)
    kept = [line for line in lines if _history_iteration(line) <= iteration]
    if kept != lines:
        write_atomic(path, "".join(kept).encode())


def _history_iteration(line: str) -> float:
    """The iteration of a ``history.jsonl`` line; infinity for a line that is not a whole record."""
    try:
        return int(json.loads(line)["iteration"]) if line.endswith("\n") else float("inf")
    except (json.JSONDecodeError, KeyError, TypeError, ValueError):
        return float("inf")


def _save_last(job: _Job, standing: _Standing) -> None:
    """``last.pt``: everything a rerun needs to continue as if never stopped (settings checked by :func:`_resume`)."""
    _save_state({"format": TRAIN_FORMAT, "profile": job.profile.name, "fingerprint": fingerprint(job.profile.to_dict()),
                 "seed": job.seed, "iteration": standing.iteration, "model": job.model.state_dict(),
                 "optimizer": job.optimizer.state_dict(), "torch_rng": torch.get_rng_state(), "best_val": standing.best_val,
                 "best_iteration": standing.best_iteration, "seconds": standing.seconds}, job.out / LAST_NAME)


def _validate(job: _Job, standing: _Standing) -> float:
    """Validation loss now; a new lowest one becomes the selection and is written to ``best.pt``."""
    step = standing.iteration
    val = validation_loss(job.model, job.val_ds, job.val_indices, job.device, job.profile.si_lambda)
    if val < standing.best_val:
        standing.best_val, standing.best_iteration = val, step
        _save_ramnet(job.model, job.out / BEST_NAME, {"iteration": step, "val_loss": val, "seed": job.seed})
    return val


def _iterate(job: _Job, standing: _Standing, run_dir: Path, stop_after: Optional[int], show: bool) -> bool:
    """Train from ``standing.iteration`` to the profile's count; False if stopped by ``stop_after`` first.

    Per iteration: one :func:`train_step` on :func:`training_batch`, a line in ``history.jsonl``, and
    every ``val_every`` / ``checkpoint_every`` iterations (and at the end) validation and ``last.pt``.
    """
    profile = job.profile
    writer = _tensorboard(run_dir, job.name, purge_step=standing.iteration + 1)
    history_path = job.out / HISTORY_NAME
    with writing(history_path):
        history = open(history_path, "a")
    job.model.train()
    bar = tqdm(total=profile.iterations, initial=standing.iteration, desc=f"train {job.name}", unit="it", dynamic_ncols=True,
               disable=not show)
    try:
        for it in range(standing.iteration, profile.iterations):
            if stop_after is not None and it >= stop_after:
                return False
            t0 = time.perf_counter()
            batch = training_batch(job.train_ds, it, profile.batch_size, job.seed, job.device)
            loss = train_step(job.model, job.optimizer, batch, profile.si_lambda)
            standing.seconds += time.perf_counter() - t0
            standing.iteration = step = it + 1
            loss_value = loss.item()
            record: dict[str, Any] = {"iteration": step, "loss": loss_value}
            if writer is not None:
                writer.add_scalar("loss/train", loss_value, step)
            if step % profile.val_every == 0 or step == profile.iterations:
                record["val_loss"] = _validate(job, standing)
                if writer is not None:
                    writer.add_scalar("loss/val", record["val_loss"], step)
            with writing(history_path):
                history.write(json.dumps(record) + "\n")
                history.flush()
            bar.set_postfix(loss=f"{loss_value:.4f}", best_val=f"{standing.best_val:.4f}")
            bar.update(1)
            if step % profile.checkpoint_every == 0 or step == profile.iterations:
                _save_last(job, standing)
    finally:
        bar.close()
        with writing(history_path):  # the last line may still be buffered
            history.close()
        if writer is not None:
            writer.close()
    return True


def _summary(job: _Job, standing: _Standing) -> dict[str, Any]:
    """``done.json``: what was trained, the selection, the cost."""
    iterations = job.profile.iterations
    return {
        "model": job.name,
        "iterations": iterations,
        "seed": job.seed,
        "best_iteration": standing.best_iteration,
        "best_val_loss": standing.best_val,
        "train_seconds": standing.seconds,
        "seconds_per_iteration": standing.seconds / max(iterations, 1),
        "parameters": sum(p.numel() for p in job.model.parameters()),
        "train_samples": len(job.train_ds),
        "val_samples": len(job.val_indices),
        "device": str(job.device),
        "threads": torch.get_num_threads(),
        "fingerprint": fingerprint(job.profile.to_dict()),
    }


def train_model(
    name: str,
    profile: Profile,
    data_root: Path,
    run_dir: Path,
    *,
    seed: int = 0,
    device: str = "cpu",
    stop_after: Optional[int] = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Train model ``name`` under ``profile``; resume from ``last.pt`` if there is one.

    Args:
        stop_after: stop (as if interrupted) once this many iterations in total are done; for tests.

    Returns:
        the ``done.json`` summary (iterations, best iteration and validation loss, seconds per
        iteration, parameters), or ``{"interrupted": True, ...}`` when stopped by ``stop_after``.
    """
    out = model_dir(run_dir, name)
    with writing(out):
        out.mkdir(parents=True, exist_ok=True)
    summary = _finished(out, profile, seed)
    if summary is not None:
        log.info("%s: already trained (%s), skipped", name, out / DONE_NAME)
        return summary
    job = _prepare(name, profile, data_root, out, seed, torch.device(device))
    standing = _resume(job, Path(run_dir))
    if not _iterate(job, standing, run_dir, stop_after, show=progress):
        return {"interrupted": True, "iteration": standing.iteration}
    _save_ramnet(job.model, out / FINAL_NAME, {"iteration": profile.iterations, "seed": seed})
    summary = _summary(job, standing)
    write_atomic(out / DONE_NAME, (json.dumps(summary, indent=1) + "\n").encode())
    return summary


def train_task(name: str, profile_name: str, data_root: str, run_dir: str, seed: int, threads: int) -> dict[str, Any]:
    """One model's training as a self-contained task (a Ray task with one GPU, or a local call)."""
    from benchmark.profiles import get_profile

    torch.set_num_threads(threads)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    return train_model(name, get_profile(profile_name), Path(data_root), Path(run_dir), seed=seed, device=device, progress=False)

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
``weights_only=True``.

Files under ``RUN_DIR/models/<name>/``: ``last.pt``, ``best.pt`` and ``final.pt`` (the last two are
:func:`ramnet.save_checkpoint` files), ``history.jsonl`` (losses), ``done.json``; TensorBoard logs in
``RUN_DIR/tensorboard/<name>`` when ``tensorboard`` is installed.
"""

import json
import logging
import os
import time
from pathlib import Path
from typing import Any, Optional

import numpy as np
import torch
from tqdm import tqdm

import ramnet
from ramnet.baselines import RecurrentUNet, RecurrentUNetState
from ramnet.datasets import SequenceDataset
from ramnet.representations import DepthEncoding

from benchmark.profiles import Profile

__all__ = ["train_model", "train_step", "training_samples", "model_dir", "build", "collate", "run_model", "TRAIN_FORMAT"]

log = logging.getLogger(__name__)

TRAIN_FORMAT = "benchmark-train-state/1"


def model_dir(run_dir: Path, name: str) -> Path:
    return Path(run_dir) / "models" / name


def build(name: str, profile: Profile, seed: int) -> torch.nn.Module:
    torch.manual_seed(seed)
    return ramnet.build_model(name, **profile.model_options())


def collate(items: list[dict[str, Any]]) -> dict[str, torch.Tensor]:
    keys = ("events", "image", "prev_image", "depth", "valid")
    return {k: torch.stack([it[k] for it in items]) for k in keys}


def run_model(model: torch.nn.Module, batch: dict[str, torch.Tensor]) -> torch.Tensor:
    """Predictions (N, L, S, 1, H, W) of any of the five models on a training batch."""
    state = None
    if isinstance(model, RecurrentUNet) and model.mode == "ei":
        state = RecurrentUNetState(None, batch["prev_image"])
    predictions, _ = model(batch["events"], batch["image"], state)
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


def _fingerprint(profile: Profile) -> str:
    """The training settings a checkpoint must share to be resumed (all but the iteration count and notes)."""
    settings = {k: v for k, v in profile.to_dict().items() if k not in ("iterations", "notes")}
    return json.dumps(settings, sort_keys=True)


def _atomic_save(obj: Any, path: Path) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _save_ramnet(model: torch.nn.Module, path: Path, extra: dict[str, Any]) -> None:
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    ramnet.save_checkpoint(tmp, model, depth_encoding=DepthEncoding(), extra=extra)
    os.replace(tmp, path)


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
    model.eval()
    total = 0.0
    for i in indices:
        total += float(_loss(model, _load_batch(ds, [(0, i)], device), si_lambda))
    model.train()
    return total / max(len(indices), 1)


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
    out.mkdir(parents=True, exist_ok=True)
    done_path = out / "done.json"
    if done_path.exists():
        summary = json.loads(done_path.read_text())
        if summary.get("iterations") == profile.iterations and summary.get("seed") == seed and summary.get("fingerprint", _fingerprint(profile)) == _fingerprint(profile):
            log.info("%s: already trained (%s), skipped", name, done_path)
            return summary
    dev = torch.device(device)
    model = build(name, profile, seed).to(dev)
    optimizer = torch.optim.Adam(model.parameters(), lr=profile.lr)
    train_ds = training_samples(profile, data_root, model.event_input, seed)
    val_ds = SequenceDataset(data_root, "val", step=profile.step, crop_size=None, hflip=False,
                             sequence_length=profile.sequence_length, event_input=model.event_input, seed=seed)
    if len(train_ds) == 0 or len(val_ds) == 0:
        raise ValueError(f"{data_root}: no training or validation sample of {profile.sequence_length} packages; render longer sequences")
    val_indices = sorted({int(i) for i in np.linspace(0, len(val_ds) - 1, min(profile.val_samples, len(val_ds)))})

    start, best_val, best_iteration, seconds = 0, float("inf"), 0, 0.0
    last_path = out / "last.pt"
    if last_path.exists():
        state = torch.load(last_path, map_location=dev, weights_only=True)
        if (state.get("format") != TRAIN_FORMAT or state.get("seed") != seed or state.get("profile") != profile.name
                or state.get("fingerprint", _fingerprint(profile)) != _fingerprint(profile)):
            raise ValueError(f"{last_path}: from a run with other settings (profile {state.get('profile')}, seed {state.get('seed')}); use another --out")
        model.load_state_dict(state["model"])
        optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["torch_rng"].cpu())
        start, best_val, best_iteration, seconds = int(state["iteration"]), float(state["best_val"]), int(state["best_iteration"]), float(state["seconds"])
        log.info("%s: resumed from %s at iteration %d", name, last_path, start)

    writer = _tensorboard(run_dir, name, purge_step=start + 1)
    history = open(out / "history.jsonl", "a")
    model.train()
    bar = tqdm(total=profile.iterations, initial=start, desc=f"train {name}", unit="it", dynamic_ncols=True, disable=not progress)
    try:
        for it in range(start, profile.iterations):
            if stop_after is not None and it >= stop_after:
                return {"interrupted": True, "iteration": it}
            t0 = time.perf_counter()
            batch = _load_batch(train_ds, _batch_indices(it, profile.batch_size, len(train_ds), seed), dev)
            loss = train_step(model, optimizer, batch, profile.si_lambda)
            seconds += time.perf_counter() - t0
            step = it + 1
            loss_value = loss.item()
            record: dict[str, Any] = {"iteration": step, "loss": loss_value}
            if writer is not None:
                writer.add_scalar("loss/train", loss_value, step)
            if step % profile.val_every == 0 or step == profile.iterations:
                val = validation_loss(model, val_ds, val_indices, dev, profile.si_lambda)
                record["val_loss"] = val
                if writer is not None:
                    writer.add_scalar("loss/val", val, step)
                if val < best_val:
                    best_val, best_iteration = val, step
                    _save_ramnet(model, out / "best.pt", {"iteration": step, "val_loss": val, "seed": seed})
            history.write(json.dumps(record) + "\n")
            history.flush()
            bar.set_postfix(loss=f"{loss_value:.4f}", best_val=f"{best_val:.4f}")
            bar.update(1)
            if step % profile.checkpoint_every == 0 or step == profile.iterations:
                _atomic_save({"format": TRAIN_FORMAT, "profile": profile.name, "fingerprint": _fingerprint(profile), "seed": seed, "iteration": step,
                              "model": model.state_dict(), "optimizer": optimizer.state_dict(), "torch_rng": torch.get_rng_state(),
                              "best_val": best_val, "best_iteration": best_iteration, "seconds": seconds}, last_path)
    finally:
        bar.close()
        history.close()
        if writer is not None:
            writer.close()
    _save_ramnet(model, out / "final.pt", {"iteration": profile.iterations, "seed": seed})
    summary = {
        "model": name,
        "iterations": profile.iterations,
        "seed": seed,
        "best_iteration": best_iteration,
        "best_val_loss": best_val,
        "train_seconds": seconds,
        "seconds_per_iteration": seconds / max(profile.iterations, 1),
        "parameters": sum(p.numel() for p in model.parameters()),
        "train_samples": len(train_ds),
        "val_samples": len(val_indices),
        "device": str(dev),
        "threads": torch.get_num_threads(),
        "fingerprint": _fingerprint(profile),
    }
    done_path.write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def train_task(name: str, profile_name: str, data_root: str, run_dir: str, seed: int, threads: int) -> dict[str, Any]:
    """One model's training as a self-contained task (a Ray task with one GPU, or a local call)."""
    from benchmark.profiles import get_profile

    torch.set_num_threads(threads)
    device = "cuda" if torch.cuda.is_available() else "cpu"
    return train_model(name, get_profile(profile_name), Path(data_root), Path(run_dir), seed=seed, device=device, progress=False)

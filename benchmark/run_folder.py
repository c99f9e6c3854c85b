"""The run folder (``--out``), checked before any work starts: a rerun never fails after the data stage.

A run folder belongs to one profile and seed: ``benchmark run`` continues it (finished models are
reused, a model's training resumes from its ``last.pt``) only with the settings it was made with.
:func:`check_run_folder` reads what a rerun would read (``results.json``, each model's ``last.pt``
and ``done.json``, the ``best.pt`` of finished models) and checks that the folder can be written,
leaving nothing behind, so a refused run leaves no trace.
"""

import json
import tempfile
from pathlib import Path
from typing import Any

from benchmark.errors import RunFolderError
from benchmark.profiles import MODEL_NAMES, Profile
from benchmark.report import RESULTS_FORMAT, RESULTS_NAME
from benchmark.train import check_model_folder, check_settings, fingerprint, model_dir

__all__ = ["check_run_folder"]


def _check_writable(run_dir: Path) -> None:
    """The folder can be created (if missing) and written: tried, and what the try created is removed again.

    Raises:
        RunFolderError: it cannot (a file in the way, a read-only or missing file system); naming it and the fix.
    """
    missing = [p for p in (run_dir.absolute(), *run_dir.absolute().parents) if not p.exists()]
    created: list[Path] = []
    try:
        for folder in reversed(missing):
            folder.mkdir()
            created.append(folder)
        with tempfile.TemporaryFile(dir=run_dir):
            pass
    except OSError as exc:
        raise RunFolderError(f"--out {run_dir}: cannot write there ({exc.strerror or exc}); choose another --out") from None
    finally:
        for folder in reversed(created):
            folder.rmdir()


def _recorded_results(path: Path, run_dir: Path) -> dict[str, Any]:
    """The settings a ``results.json`` records (``fingerprint``, ``seed``), as in a model's files.

    Raises:
        RunFolderError: the file is not a results file of ``benchmark run``, which the run would replace.
    """
    try:
        results = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError, OSError):
        results = None
    if not isinstance(results, dict) or results.get("format") != RESULTS_FORMAT:
        raise RunFolderError(f"{path}: not written by `benchmark run` (expected format {RESULTS_FORMAT!r}), and the run "
                             f"would replace it; choose another --out, or move that file away")
    config = results.get("config") if isinstance(results.get("config"), dict) else {}
    profile = config.get("profile") if isinstance(config.get("profile"), dict) else {}
    return {"fingerprint": fingerprint(profile), "seed": config.get("seed")}


def check_run_folder(run_dir: Path, profile: Profile, seed: int) -> None:
    """Refuse, before any data is generated, a ``--out`` this run cannot write or continue.

    Raises:
        RunFolderError, FormatError: the folder is not writable, holds a run with other settings, or
            a file the run would read is foreign or damaged; the message names it, what differs or is
            wrong, and the fix.
    """
    run_dir = Path(run_dir)
    _check_writable(run_dir)
    results = run_dir / RESULTS_NAME
    if results.exists():
        check_settings(results, _recorded_results(results, run_dir), profile, seed, run_dir)
    for name in MODEL_NAMES:  # every model's folder, also of models this run does not train: it is one run
        if model_dir(run_dir, name).is_dir():
            check_model_folder(model_dir(run_dir, name), profile, seed, run_dir)

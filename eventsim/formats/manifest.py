"""``dataset.json``: the manifest of a dataset folder (docs/FORMAT.md).

It lists every sequence with its town, split and seed, the configuration each stage ran with, and
for every file its size and sha256. Only the parent process of a command writes it, after each
finished sequence, always to a temporary name first and then renamed, so a crash never leaves a
half-written manifest.
"""

import hashlib
import json
import os
import re
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

from eventsim.errors import FormatError
from eventsim.version import __version__

__all__ = [
    "MANIFEST_NAME",
    "MANIFEST_FORMAT",
    "file_digest",
    "load_manifest",
    "save_manifest",
    "record_file",
    "record_unlisted",
    "sequence_key",
    "parse_sequence_key",
    "SEQUENCE_GLOB",
    "atomic_write_bytes",
]

MANIFEST_NAME = "dataset.json"
MANIFEST_FORMAT = "eventsim-dataset/1"
_CHUNK = 1 << 20


#: the sequence folders of a dataset root, for ``Path.glob``
SEQUENCE_GLOB = "town[0-9][0-9]/seq_[0-9][0-9][0-9][0-9]"
_KEY = re.compile(r"^town(\d{2})/seq_(\d{4})$")


def sequence_key(town: int, index: int) -> str:
    """Folder of a sequence relative to the dataset root, e.g. ``town01/seq_0003``."""
    return f"town{town:02d}/seq_{index:04d}"


def parse_sequence_key(key: str) -> tuple[int, int] | None:
    """(town, index) of a key ``townNN/seq_NNNN``; None for anything else."""
    m = _KEY.match(key)
    return (int(m.group(1)), int(m.group(2))) if m else None


def file_digest(path: Path) -> dict[str, Any]:
    """Size in bytes and sha256 of a file, or of a directory tree (a zarr store).

    A directory's digest hashes each file's relative path and contents in sorted order, so it
    is independent of the order the file system lists them in.
    """
    path = Path(path)
    if path.is_file():
        files = [path]
    elif path.is_dir():
        files = sorted(p for p in path.rglob("*") if p.is_file())
    else:
        raise FormatError(f"{path}: does not exist")
    digest = hashlib.sha256()
    size = 0
    for f in files:
        if f != path:
            digest.update(f.relative_to(path).as_posix().encode() + b"\0")
        with open(f, "rb") as fh:
            while block := fh.read(_CHUNK):
                digest.update(block)
                size += len(block)
    return {"size": size, "sha256": digest.hexdigest()}


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file and a rename."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    with open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def load_manifest(root: Path) -> dict[str, Any]:
    """The manifest of ``root``, or a new empty one if the folder has none yet."""
    path = Path(root) / MANIFEST_NAME
    if not path.exists():
        return {"format": MANIFEST_FORMAT, "configs": {}, "sequences": {}}
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not a JSON file ({exc}); move it away or delete it") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        raise FormatError(f"{path}: not an eventsim manifest (expected format {MANIFEST_FORMAT!r})")
    return manifest


def save_manifest(root: Path, manifest: dict[str, Any]) -> None:
    """Write the manifest atomically."""
    manifest["generator_version"] = __version__
    atomic_write_bytes(Path(root) / MANIFEST_NAME, (json.dumps(manifest, indent=1, sort_keys=True) + "\n").encode())


def record_file(manifest: dict[str, Any], root: Path, key: str, name: str, entry: dict[str, Any]) -> None:
    """Add or replace the digest of file ``name`` of sequence ``key`` and the sequence's fields in ``entry``.

    ``entry`` holds the sequence's own fields (town, index, split, seed...); the digest of
    ``root/key/name`` is computed here.
    """
    seq = manifest["sequences"].setdefault(key, {"files": {}})
    seq.update(entry)
    seq.setdefault("files", {})[name] = file_digest(Path(root) / key / name)


def record_unlisted(manifest: dict[str, Any], root: Path, keys: Iterable[str], name: str,
                    entry_of: Callable[[str], dict[str, Any]]) -> list[str]:
    """Record file ``name`` of each sequence of ``keys`` that the manifest does not list; save if any.

    A run killed between a file's rename and the manifest's save leaves a finished file that the
    manifest does not list: a rerun skips it as finished, so it is recorded here instead.
    ``entry_of(key)`` gives the sequence's fields, read back from the file. Returns the keys recorded.
    """
    unlisted = [key for key in keys if name not in manifest["sequences"].get(key, {}).get("files", {})]
    for key in unlisted:
        record_file(manifest, root, key, name, entry_of(key))
    if unlisted:
        save_manifest(root, manifest)
    return unlisted

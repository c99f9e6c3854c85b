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
    "manifest_problems",
    "save_manifest",
    "record_file",
    "record_unlisted",
    "verify_recorded",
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
_KEY = re.compile(r"town([0-9]{2})/seq_([0-9]{4})")  # ASCII digits, whole string: the key is a folder name
_SHA256 = re.compile(r"^[0-9a-f]{64}$")
_SHOWN = 3  # problems of a manifest's shape named in one message


def sequence_key(town: int, index: int) -> str:
    """Folder of a sequence relative to the dataset root, e.g. ``town01/seq_0003``."""
    return f"town{town:02d}/seq_{index:04d}"


def parse_sequence_key(key: str) -> tuple[int, int] | None:
    """(town, index) of a key ``townNN/seq_NNNN``; None for anything else."""
    m = _KEY.fullmatch(key)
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
    """Write ``data`` to ``path`` through a temporary file and a rename.

    On failure (a full disk, a read-only folder) ``path`` keeps its old contents, the temporary file
    is removed, and the OSError names ``path``, the file the user knows.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        tmp.unlink(missing_ok=True)
        raise OSError(exc.errno, exc.strerror, str(path)) from None


def load_manifest(root: Path) -> dict[str, Any]:
    """The manifest of ``root``, or a new empty one if the folder has none yet.

    Its shape is checked here (:func:`manifest_problems`), so every stage can index it without
    guarding each lookup, and no path it names leads out of ``root``.

    Raises:
        FormatError: not JSON, not an eventsim manifest, or of the wrong shape; the message names
            the file, what is wrong with it and the fix.
    """
    path = Path(root) / MANIFEST_NAME
    if not path.exists():
        return {"format": MANIFEST_FORMAT, "configs": {}, "sequences": {}}
    try:
        manifest = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise FormatError(f"{path}: not a JSON file ({exc}); move it away or delete it") from exc
    if not isinstance(manifest, dict) or manifest.get("format") != MANIFEST_FORMAT:
        raise FormatError(f"{path}: not an eventsim manifest (expected format {MANIFEST_FORMAT!r})")
    problems = manifest_problems(manifest)
    if problems:
        more = f" (and {len(problems) - _SHOWN} more)" if len(problems) > _SHOWN else ""
        raise FormatError(f"{path}: {'; '.join(problems[:_SHOWN])}{more}; restore it, or move it away and rerun "
                          "`eventsim render` and `eventsim convert` with the same options, which record the finished files again")
    return manifest


def manifest_problems(manifest: dict[str, Any]) -> list[str]:
    """What is wrong with the shape of a parsed manifest (one phrase each); empty if nothing.

    Sequence keys must be ``townNN/seq_NNNN`` and file names plain names (no ``/``, ``\\``, ``..``),
    so that ``root / key / name`` always lies inside the dataset folder.
    """
    problems = [f"{name!r} is a {_kind(manifest[name])}, expected an object"
                for name in ("configs", "sequences") if not isinstance(manifest.get(name, {}), dict)]
    if "sequences" not in manifest:
        problems.append("'sequences' is missing")
    sequences = manifest.get("sequences")
    if not isinstance(sequences, dict):
        return problems
    for key, entry in sequences.items():
        where = f"sequences[{key!r}]"
        if parse_sequence_key(key) is None:
            problems.append(f"sequence key {key!r} is not of the form townNN/seq_NNNN (a folder inside the dataset)")
        if not isinstance(entry, dict):
            problems.append(f"{where} is a {_kind(entry)}, expected an object")
            continue
        if not isinstance(entry.get("split", ""), str):
            problems.append(f"{where}.split is a {_kind(entry['split'])}, expected a string")
        files = entry.get("files", {})
        if not isinstance(files, dict):
            problems.append(f"{where}.files is a {_kind(files)}, expected an object")
            continue
        for name, record in files.items():
            problems.extend(f"{where}.files[{name!r}]{problem}" for problem in _file_problems(name, record))
    return problems


def _file_problems(name: str, record: Any) -> list[str]:
    """What is wrong with one ``files`` entry: its name, and its record ``{"size": int, "sha256": hex}``."""
    problems = []
    if name in ("", ".", "..") or any(c in name for c in "/\\\0"):
        problems.append(" is not a plain file name (no '/', '\\' or '..': files lie inside their sequence folder)")
    if not isinstance(record, dict):
        return [*problems, f" is a {_kind(record)}, expected an object with size and sha256"]
    size, sha256 = record.get("size"), record.get("sha256")
    if not isinstance(size, int) or isinstance(size, bool) or size < 0:
        problems.append(f".size is {json.dumps(size)}, expected a whole number of bytes >= 0")
    if not isinstance(sha256, str) or not _SHA256.match(sha256):
        problems.append(f".sha256 is {json.dumps(sha256)[:20]}, expected 64 hexadecimal digits")
    return problems


def _kind(value: Any) -> str:
    """The JSON name of a parsed value's type, for messages."""
    return {dict: "object", list: "list", str: "string", int: "number", float: "number", bool: "boolean"}.get(type(value), "null")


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


def verify_recorded(manifest: dict[str, Any], root: Path, key: str, name: str) -> None:
    """Check that ``root/key/name`` still has the size and sha256 the manifest recorded for it.

    Stages call this on what they consume, so a file changed or damaged after it was written (a
    flipped byte inside a compressed chunk decodes without error) never passes into the next stage.

    Raises:
        FormatError: the file is not recorded, missing, or differs from its record; the message names
            the file and the fix.
    """
    path = Path(root) / key / name
    want = manifest.get("sequences", {}).get(key, {}).get("files", {}).get(name)
    if want is None:
        raise FormatError(f"{path}: not recorded in {MANIFEST_NAME}, so it cannot be verified; "
                          "rerun the stage that writes it, or pass --no-verify")
    got = file_digest(path)
    if got["size"] != want.get("size") or got["sha256"] != want.get("sha256"):
        what = "size" if got["size"] != want.get("size") else "sha256"
        raise FormatError(f"{path}: {what} differs from its record in {MANIFEST_NAME} (changed or damaged since it was "
                          "written); run `eventsim validate` to see every problem, then rerun the stage that writes it "
                          "with --overwrite")

"""Finding the sequences of a dataset folder: from ``dataset.json`` and from the folders on disk."""

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from eventsim.errors import FormatError
from eventsim.formats.events_h5 import EVENTS_NAME
from eventsim.formats.manifest import MANIFEST_NAME, SEQUENCE_GLOB, load_manifest, parse_sequence_key, sequence_key
from eventsim.formats.render_zarr import RENDER_NAME
from scenes import TOWNS, town_split

__all__ = ["SequenceRef", "find_sequences", "resolve_sequence"]

@dataclass(frozen=True)
class SequenceRef:
    """One sequence folder: ``root/key`` with key ``townNN/seq_NNNN``, and its manifest entry ({} if unlisted)."""

    root: Path
    key: str
    town: int
    index: int
    split: str | None
    entry: dict[str, Any] = field(default_factory=dict, compare=False)

    @property
    def path(self) -> Path:
        return self.root / self.key

    @property
    def render_path(self) -> Path:
        return self.path / RENDER_NAME

    @property
    def events_path(self) -> Path:
        return self.path / EVENTS_NAME


def _split(town: int, index: int, entry: dict[str, Any]) -> str | None:
    """The split the manifest records, else the world's rule; None for a town the world does not know."""
    if "split" in entry:
        return entry["split"]
    return town_split(town, index) if town in TOWNS else None


def find_sequences(root: Path, manifest: dict[str, Any] | None = None) -> list[SequenceRef]:
    """Every sequence listed in ``dataset.json`` or present on disk, sorted by key.

    A folder ``townNN/seq_NNNN`` on disk that the manifest does not list is included with an
    empty entry (``validate`` reports it). Raises FormatError if ``root`` is not a folder.
    """
    root = Path(root)
    if not root.is_dir():
        raise FormatError(f"{root}: no such dataset folder")
    if manifest is None:
        manifest = load_manifest(root)
    listed = manifest.get("sequences", {})
    keys = set(listed)
    for seq_dir in root.glob(SEQUENCE_GLOB):
        if seq_dir.is_dir():
            keys.add(seq_dir.relative_to(root).as_posix())
    refs = []
    for key in sorted(keys):
        parsed = parse_sequence_key(key)
        if parsed is None:
            raise FormatError(f"{root / MANIFEST_NAME}: sequence key {key!r} is not of the form townNN/seq_NNNN")
        town, index = parsed
        entry = listed.get(key, {})
        refs.append(SequenceRef(root, key, town, index, _split(town, index, entry), entry))
    return refs


def resolve_sequence(path: Path) -> SequenceRef:
    """A sequence given by its folder (``DATA/town01/seq_0000``) or by its ``render.zarr`` inside it."""
    path = Path(path)
    if path.name == RENDER_NAME:
        path = path.parent
    if not (path / RENDER_NAME).exists():
        raise FormatError(f"{path}: not a sequence folder (no {RENDER_NAME}); give DATA/townNN/seq_NNNN")
    parsed = parse_sequence_key(f"{path.parent.name}/{path.name}")
    if parsed is None:
        raise FormatError(f"{path}: a sequence folder is named townNN/seq_NNNN")
    town, index = parsed
    root = path.parent.parent
    entry = load_manifest(root).get("sequences", {}).get(sequence_key(town, index), {}) if (root / MANIFEST_NAME).exists() else {}
    return SequenceRef(root, sequence_key(town, index), town, index, _split(town, index, entry), entry)

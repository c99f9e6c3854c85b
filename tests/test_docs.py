"""Every document the code and the docs point at is in the repository (docs/ARCHITECTURE.md)."""

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_REFERENCE = re.compile(r"\b((?:docs/)?[A-Z][A-Z_]+\.md)\b")


def _sources() -> list[Path]:
    files = [ROOT / "README.md", *ROOT.glob("docs/*.md")]
    for package in ("scenes", "eventsim", "ramnet", "benchmark", "perf", "scripts", "tests"):
        files += sorted((ROOT / package).rglob("*.py"))
    return [f for f in files if f != Path(__file__).resolve()]  # this file names a missing one on purpose


def test_every_cited_document_exists():
    missing = []
    for path in _sources():
        for name in _REFERENCE.findall(path.read_text()):
            target = ROOT / name if "/" in name else ROOT / "docs" / name
            if not target.exists() and not (ROOT / name).exists():
                missing.append(f"{path.relative_to(ROOT)}: {name}")
    assert not missing, "documents cited but not in the repository: " + ", ".join(missing)


def test_the_check_finds_a_missing_document(tmp_path):
    assert _REFERENCE.findall("see docs/DESIGN.md and README.md") == ["docs/DESIGN.md", "README.md"]
    assert not (ROOT / "docs" / "DESIGN.md").exists()

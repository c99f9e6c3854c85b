"""dataset.json: its shape is checked on load (never an AttributeError later), its paths stay inside the
dataset, and ``verify_recorded`` finds a file changed since it was written."""

import json
import tempfile
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from eventsim.errors import FormatError
from eventsim.formats.manifest import MANIFEST_FORMAT, MANIFEST_NAME, load_manifest, manifest_problems, sequence_key, verify_recorded
from eventsim.tools.dataset import find_sequences
from test_tools_common import data, flip_a_byte, pristine, run_cli  # noqa: F401 (fixtures)

KEY = "town01/seq_0000"


def _edit(root, change):
    path = root / MANIFEST_NAME
    manifest = json.loads(path.read_text())
    change(manifest)
    path.write_text(json.dumps(manifest))


def _files(m):
    return m["sequences"][KEY]["files"]


# (what is changed, words of the message)
WRONG_SHAPES = {
    "sequences_a_list": (lambda m: m.update(sequences=[]), "'sequences' is a list, expected an object"),
    "sequences_missing": (lambda m: m.pop("sequences"), "'sequences' is missing"),
    "configs_a_string": (lambda m: m.update(configs="x"), "'configs' is a string, expected an object"),
    "entry_a_string": (lambda m: m["sequences"].update({KEY: "x"}), f"sequences['{KEY}'] is a string, expected an object"),
    "files_a_list": (lambda m: m["sequences"][KEY].update(files=[]), f"sequences['{KEY}'].files is a list, expected an object"),
    "file_a_string": (lambda m: _files(m).update({"render.zarr": "abc"}),
                      f"sequences['{KEY}'].files['render.zarr'] is a string, expected an object with size and sha256"),
    "size_a_string": (lambda m: _files(m)["events.h5"].update(size="12"), ".files['events.h5'].size is \"12\", expected a whole number"),
    "size_a_fraction": (lambda m: _files(m)["events.h5"].update(size=1.5), ".size is 1.5, expected a whole number"),
    "size_negative": (lambda m: _files(m)["events.h5"].update(size=-1), ".size is -1, expected a whole number of bytes >= 0"),
    "size_a_boolean": (lambda m: _files(m)["events.h5"].update(size=True), ".size is true, expected a whole number"),
    "sha256_missing": (lambda m: _files(m)["events.h5"].pop("sha256"), ".sha256 is null, expected 64 hexadecimal digits"),
    "split_a_number": (lambda m: m["sequences"][KEY].update(split=3), ".split is a number, expected a string"),
    "key_up_and_out": (lambda m: m["sequences"].update({"../x": m["sequences"][KEY]}), "sequence key '../x' is not of the form townNN/seq_NNNN"),
    "key_absolute": (lambda m: m["sequences"].update({"/etc": {}}), "sequence key '/etc' is not of the form townNN/seq_NNNN"),
    "file_name_up": (lambda m: _files(m).update({"../../x": _files(m)["events.h5"]}), "files['../../x'] is not a plain file name"),
    "file_name_with_slash": (lambda m: _files(m).update({"a/b": _files(m)["events.h5"]}), "files['a/b'] is not a plain file name"),
}


@pytest.mark.parametrize("case", sorted(WRONG_SHAPES))
def test_a_wrong_shape_is_a_format_error_naming_dataset_json(data, case):
    change, words = WRONG_SHAPES[case]
    _edit(data, change)
    with pytest.raises(FormatError) as info:
        load_manifest(data)
    message = str(info.value)
    assert message.startswith(f"{data / MANIFEST_NAME}: ") and words in message, message
    assert "rerun `eventsim render` and `eventsim convert` with the same options" in message


@pytest.mark.parametrize("command", ["info", "export", "convert"])
@pytest.mark.parametrize("case", ["sequences_a_list", "file_a_string", "key_up_and_out"])
def test_commands_report_a_wrong_shape_in_one_line(data, tmp_path, command, case):
    change, words = WRONG_SHAPES[case]
    _edit(data, change)
    args = {"info": ["info", data], "export": ["export", "--format", "eventscape", data, tmp_path / "ES"], "convert": ["convert", data]}[command]
    code, out = run_cli(*args)
    assert code == 2 and f"error: {data / MANIFEST_NAME}: " in out and words in out, out
    assert not (tmp_path / "ES").exists() and not (tmp_path / "ES.partial").exists()


def test_validate_lists_a_wrong_shape_and_goes_on(data):
    _edit(data, WRONG_SHAPES["file_a_string"][0])
    code, out = run_cli("validate", data)
    assert code == 1
    assert f"{data / MANIFEST_NAME}: {WRONG_SHAPES['file_a_string'][1]}" in out
    assert f"{data / KEY}: sequence folder is not listed in dataset.json" in out  # the folders on disk are still checked


def test_many_problems_are_counted_in_one_line(data):
    _edit(data, lambda m: m["sequences"].update({f"../{i}": {} for i in range(5)}))
    message = str(pytest.raises(FormatError, load_manifest, data).value)
    assert message.count("is not of the form") == 3 and "(and 2 more)" in message and "\n" not in message


def test_a_good_manifest_loads(pristine):
    assert manifest_problems(load_manifest(pristine)) == []


# --- any JSON at all: a list of problems, or a manifest whose every path lies inside the dataset

_JSON = st.recursive(st.none() | st.booleans() | st.integers() | st.floats(allow_nan=True) | st.text(max_size=5),
                     lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=5), inner, max_size=3), max_leaves=8)
_KEYS = st.sampled_from([KEY, "town05/seq_0001", "../x", "/etc", "town01/seq_0000/..", "town01/../seq_0000", "town01/seq_0000\n", ""]) | st.text(max_size=12)
_NAMES = st.sampled_from(["render.zarr", "events.h5", "..", ".", "a/b", "../x", "/etc/passwd", "a\\b", ""]) | st.text(max_size=8)
_RECORD = st.fixed_dictionaries({"size": st.integers() | _JSON, "sha256": st.just("0" * 64) | _JSON})
_ENTRY = st.fixed_dictionaries({"files": st.dictionaries(_NAMES, _RECORD | _JSON, max_size=3) | _JSON},
                               optional={"split": st.just("train") | _JSON})
_MANIFEST = st.fixed_dictionaries({"format": st.just(MANIFEST_FORMAT)},
                                  optional={"sequences": st.dictionaries(_KEYS, _ENTRY | _JSON, max_size=3) | _JSON, "configs": _JSON})


@settings(max_examples=300, deadline=None)
@given(_MANIFEST)
def test_any_json_is_refused_or_confined(manifest):
    problems = manifest_problems(manifest)
    assert all(isinstance(p, str) and p for p in problems)
    if problems:
        return
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp).resolve()
        for ref in find_sequences(root, manifest):
            assert sequence_key(ref.town, ref.index) == ref.key  # the key is exactly the folder name
            for name, record in ref.entry.get("files", {}).items():
                path = (ref.path / name).resolve()
                assert path.parent == root / ref.key and record["size"] >= 0


# --- verify_recorded


def test_verify_recorded_passes_the_files_as_written(pristine):
    manifest = load_manifest(pristine)
    for name in ("render.zarr", "events.h5"):
        verify_recorded(manifest, pristine, KEY, name)


@pytest.mark.parametrize("damage, name, words", [
    ("flip", "render.zarr", "sha256 differs from its record in dataset.json"),
    ("flip", "events.h5", "sha256 differs from its record in dataset.json"),
    ("truncate", "events.h5", "size differs from its record in dataset.json"),
    ("unrecord", "events.h5", "not recorded in dataset.json, so it cannot be verified"),
    ("delete", "events.h5", "does not exist"),
])
def test_verify_recorded_finds_a_changed_file(data, damage, name, words):
    path = data / KEY / name
    manifest = load_manifest(data)
    if damage == "flip":
        flip_a_byte(path)
    elif damage == "truncate":
        path.write_bytes(path.read_bytes()[:-10])
    elif damage == "unrecord":
        del manifest["sequences"][KEY]["files"][name]
    else:
        path.unlink()
    with pytest.raises(FormatError, match=f"^{path}: ") as info:
        verify_recorded(manifest, data, KEY, name)
    assert words in str(info.value)


def test_a_failed_manifest_write_keeps_the_old_one_and_names_it(tmp_path, monkeypatch):
    import errno
    import os

    from eventsim.formats.manifest import atomic_write_bytes

    target = tmp_path / "dataset.json"
    target.write_bytes(b"old")

    def full_disk(fd):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(os, "fsync", full_disk)
    with pytest.raises(OSError) as info:
        atomic_write_bytes(target, b"new")
    assert info.value.errno == errno.ENOSPC and info.value.filename == str(target)
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["dataset.json"]

"""`eventsim export`: nothing outside OUT is ever deleted or rewritten, whatever OUT and OUT.partial are."""

import json
import os
import shutil
import subprocess

import pytest

from eventsim.errors import ConfigError
from eventsim.tools.export import MARKER_FORMAT, MARKER_NAME, check_out
from eventsim.version import __version__
from test_tools_common import data, pristine, read_only, run_cli, snapshot, tmpfs  # noqa: F401 (fixtures)

EXPORT = ("export", "--format", "eventscape")


def _refused(*args, words):
    code, out = run_cli(*EXPORT, *args)
    assert code == 2, out
    for word in words:
        assert word in out, out
    return out


def test_export_into_a_parent_of_the_dataset_leaves_it_untouched(data, tmp_path):
    """The case that deleted the dataset: OUT holds DATA, with --overwrite."""
    before = snapshot(tmp_path)
    _refused(data, tmp_path, "--overwrite", words=["holds the dataset", str(data), "choose an OUT outside"])
    assert snapshot(tmp_path) == before
    assert not (tmp_path.parent / f"{tmp_path.name}.partial").exists()


@pytest.mark.parametrize("where", ["same", "inside", "link_to_data", "link_to_parent", "link_inside"])
def test_export_refuses_the_dataset_and_its_relatives(data, tmp_path, where):
    (tmp_path / "link").symlink_to({"link_to_parent": tmp_path}.get(where, data))
    out = {"same": data, "inside": data / "ES", "link_to_data": tmp_path / "link", "link_to_parent": tmp_path / "link",
           "link_inside": tmp_path / "link" / "ES"}[where]
    before = snapshot(tmp_path)
    words = {"same": ["OUT is the dataset folder itself"], "inside": ["inside the dataset folder"],
             "link_to_data": ["(-> ", "OUT is the dataset folder itself"], "link_to_parent": ["(-> ", "holds the dataset"],
             "link_inside": ["inside the dataset folder"]}[where]
    _refused(data, out, "--overwrite", words=words)
    assert snapshot(tmp_path) == before


def test_a_dataset_named_like_the_partial_folder_is_not_deleted(pristine, tmp_path):
    data = tmp_path / "ES.partial"
    shutil.copytree(pristine, data)
    before = snapshot(tmp_path)
    _refused(data, tmp_path / "ES", words=["holds the dataset"])
    assert snapshot(tmp_path) == before


def test_overwrite_replaces_only_an_earlier_export(data, tmp_path):
    out = tmp_path / "ES"
    out.write_text("mine")
    before = snapshot(tmp_path)
    _refused(data, out, "--overwrite", words=[f"Directory '{out}' is a file"])  # click's check of OUT
    with pytest.raises(ConfigError, match="a file, not an earlier export, so --overwrite does not replace it"):
        check_out(data, out, overwrite=True)
    out.unlink()
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    _refused(data, out, "--overwrite", words=[str(out), "not an earlier eventsim export", "--overwrite does not replace it"])
    assert snapshot(tmp_path) == {**before, "ES": ("dir",), "ES/notes.txt": b"mine"}
    (out / "notes.txt").unlink()  # an empty folder holds nothing to lose
    assert run_cli(*EXPORT, "--split", "val", data, out, "--overwrite")[0] == 0
    marker = json.loads((out / MARKER_NAME).read_text())
    assert marker["format"] == MARKER_FORMAT and marker["generator_version"] == __version__
    assert marker["source"] == str(data.resolve()) and marker["sequences"] == ["town05/seq_0000"] and marker["verified"]
    assert run_cli(*EXPORT, "--split", "test", data, out, "--overwrite")[0] == 0
    assert sorted(os.listdir(out)) == [MARKER_NAME, "test"]
    assert sorted(os.listdir(tmp_path)) == ["DATA", "ES"]  # no .partial, no earlier export left aside


def test_overwrite_through_a_symlink_replaces_the_target_and_keeps_the_link(data, tmp_path):
    real, link = tmp_path / "real", tmp_path / "ES"
    assert run_cli(*EXPORT, "--split", "val", data, real)[0] == 0
    link.symlink_to(real)
    assert run_cli(*EXPORT, "--split", "test", data, link, "--overwrite")[0] == 0
    assert link.is_symlink() and os.readlink(link) == str(real)
    assert sorted(os.listdir(real)) == [MARKER_NAME, "test"]
    other = tmp_path / "other"
    other.mkdir()
    (other / "keep").write_text("mine")
    link.unlink()
    link.symlink_to(other)
    before = snapshot(tmp_path)
    _refused(data, link, "--overwrite", words=[f"{link} (-> {other})", "not an earlier eventsim export"])
    assert snapshot(tmp_path) == before


def test_a_dangling_symlink_out_is_refused(data, tmp_path):
    (tmp_path / "ES").symlink_to(tmp_path / "nowhere" / "ES")
    _refused(data, tmp_path / "ES", "--overwrite", words=["a symbolic link to", "which does not exist"])
    assert not (tmp_path / "nowhere").exists()


def test_stale_partial_folder_of_an_interrupted_export_is_replaced(data, tmp_path):
    stale = tmp_path / "ES.partial"
    stale.mkdir()
    (stale / MARKER_NAME).write_text("{}")
    (stale / "half").write_text("x")
    assert run_cli(*EXPORT, data, tmp_path / "ES")[0] == 0
    assert not stale.exists() and (tmp_path / "ES" / "train").is_dir()


@pytest.mark.parametrize("kind", ["foreign_folder", "file", "dangling_link", "link_to_a_folder"])
def test_a_stale_partial_that_is_not_ours_is_refused_and_kept(data, tmp_path, kind):
    stale, elsewhere = tmp_path / "ES.partial", tmp_path / "elsewhere"
    elsewhere.mkdir()
    (elsewhere / "keep").write_text("mine")
    if kind == "foreign_folder":
        stale.mkdir()
        (stale / "keep").write_text("mine")
    elif kind == "file":
        stale.write_text("mine")
    else:
        stale.symlink_to(elsewhere if kind == "link_to_a_folder" else tmp_path / "nowhere")
    words = {"foreign_folder": ["not left by an interrupted eventsim export"], "file": ["a file is where the export writes"],
             "dangling_link": ["a symbolic link"], "link_to_a_folder": ["a symbolic link"]}[kind]
    before = snapshot(tmp_path)
    _refused(data, tmp_path / "ES", words=[str(stale), *words])
    assert snapshot(tmp_path) == before


def test_read_only_parent_of_out(data, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    with read_only(ro):
        _refused(data, ro / "ES", words=[f"{ro / 'ES.partial'}: cannot create the export folder", "choose an OUT in a folder you can write"])
        assert os.listdir(ro) == []


def test_read_only_earlier_export_is_kept(data, tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    with tmpfs(disk, "size=4m"):
        assert run_cli(*EXPORT, "--split", "val", data, disk / "ES")[0] == 0
        subprocess.run(["mount", "-o", "remount,ro", str(disk)], check=True)
        before = snapshot(tmp_path)
        _refused(data, disk / "ES", "--overwrite", words=["cannot create the export folder", "Read-only file system"])
        assert snapshot(tmp_path) == before


def test_an_earlier_export_that_cannot_be_moved_is_kept(data, tmp_path):
    """OUT is a mount point: the finished export cannot take its place, so it is removed and OUT stays as it was."""
    out = tmp_path / "ES"
    out.mkdir()
    assert run_cli(*EXPORT, "--split", "val", data, tmp_path / "first")[0] == 0
    with tmpfs(out, "size=4m"):
        shutil.copytree(tmp_path / "first", out, dirs_exist_ok=True)
        before = snapshot(tmp_path)
        _refused(data, out, "--overwrite", words=[f"{out}: the finished export cannot be moved into place", "nothing was changed there"])
        assert snapshot(tmp_path) == before


def test_full_disk_leaves_nothing(data, tmp_path):
    disk = tmp_path / "disk"
    disk.mkdir()
    with tmpfs(disk, "size=256k"):
        _refused(data, disk / "ES", words=[f"{disk / 'ES'}: the export could not be written", "MB were free on its disk", "nothing was kept"])
        assert os.listdir(disk) == []

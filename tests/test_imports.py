"""Imports point one way, scenes <- eventsim <- ramnet <- benchmark, and the tools stay light.

A stage may import an earlier one, never a later one (docs/ARCHITECTURE.md): the world does not
know the generator, the generator does not know the models, and none of them knows the
benchmark. Every import statement counts, also those inside functions that run only sometimes.
"""

import ast
import subprocess
import sys
from pathlib import Path

import click
import pytest
from click.testing import CliRunner

REPO = Path(__file__).resolve().parents[1]
ORDER = ("scenes", "eventsim", "ramnet", "benchmark")


def _imported(tree: ast.AST) -> list[tuple[int, str]]:
    """(line, module) of every absolute import in ``tree``, at any depth, ``importlib.import_module("...")`` included."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            found.append((node.lineno, node.module))
        elif isinstance(node, ast.Call) and node.args and isinstance(node.args[0], ast.Constant) and isinstance(node.args[0].value, str):
            func = node.func
            name = func.attr if isinstance(func, ast.Attribute) else func.id if isinstance(func, ast.Name) else None
            if name in ("import_module", "__import__"):
                found.append((node.lineno, node.args[0].value))
    return sorted(found)


def _backward(package: str, source: str) -> list[tuple[int, str]]:
    """The imports of ``source`` (a module of ``package``) that name a later package."""
    later = ORDER[ORDER.index(package) + 1 :]
    return [(line, module) for line, module in _imported(ast.parse(source)) if module.split(".")[0] in later]


def test_the_walker_sees_imports_at_every_depth():
    source = (
        "import numpy\n"
        "from scenes import TOWNS\n"
        "def f():\n"
        "    import ramnet.registry\n"
        "    class C:\n"
        "        def g(self):\n"
        "            from benchmark.train import train_model\n"
        "    return importlib.import_module('benchmark.cli')\n"
    )
    assert _backward("eventsim", source) == [(4, "ramnet.registry"), (7, "benchmark.train"), (8, "benchmark.cli")]
    assert _backward("scenes", "from eventsim.errors import SceneError\n") == [(1, "eventsim.errors")]
    assert _backward("benchmark", source) == []


@pytest.mark.parametrize("package", ORDER)
def test_no_module_imports_a_later_package(package):
    modules = sorted((REPO / package).rglob("*.py"))
    assert modules, f"{REPO / package}: no modules found"
    backward = [
        f"{path.relative_to(REPO)}:{line}: imports {module}"
        for path in modules
        for line, module in _backward(package, path.read_text())
    ]
    assert not backward, f"{package} may import only {', '.join(ORDER[: ORDER.index(package)]) or 'none of the others'}:\n" + "\n".join(backward)


def test_export_loads_neither_torch_nor_ramnet(tmp_path):
    """``eventsim export`` builds NumPy voxel grids: neither importing it nor exporting pulls in the models."""
    code = (
        "import sys\n"
        "from pathlib import Path\n"
        "from eventsim.tools.export import export_eventscape\n"
        "from test_tools_common import write_sequence\n"
        "root = Path(sys.argv[1])\n"
        "write_sequence(root / 'DATA', 1, 0)\n"
        "export_eventscape(root / 'DATA', root / 'ES')\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'torch', 'ramnet'}))\n"
    )
    result = subprocess.run([sys.executable, "-c", code, str(tmp_path)], cwd=REPO / "tests", capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert any((tmp_path / "ES").rglob("*_voxel.npy")), "the export wrote no voxel grids, so it proved nothing"
    assert result.stdout.strip().splitlines()[-1] == "[]", result.stdout + result.stderr


def test_the_command_lines_start_without_torch():
    """``benchmark run --help`` lists the models from ramnet.names; the networks load only when a run needs them."""
    code = (
        "import sys\n"
        "import benchmark.cli, eventsim.cli, ramnet\n"
        "assert ramnet.build_model.__module__ == 'ramnet.registry'  # the lazy face still resolves\n"
        "print('torch' in sys.modules)\n"
    )
    probe = "import sys, benchmark.cli, eventsim.cli, ramnet; print('torch' in sys.modules)"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "False", "importing the command lines loaded torch"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip() == "True"


@pytest.mark.parametrize("argv", [["--help"], ["convert", "--help"], ["render", "--help"], ["info", "--help"]])
def test_eventsim_help_loads_no_heavy_library(argv):
    """`eventsim ... --help` needs click only: numba, zarr, h5py, torch, mujoco and OpenCV load when a command runs."""
    heavy = ["numba", "zarr", "h5py", "torch", "mujoco", "cv2"]
    code = (
        "import sys\n"
        "from eventsim.cli import main\n"
        f"sys.argv = ['eventsim', *{argv!r}]\n"
        "try:\n"
        "    main()\n"
        "except SystemExit as exc:\n"
        "    assert exc.code == 0, exc.code\n"
        f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({heavy!r})))\n"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 0, result.stderr
    assert result.stdout.strip().splitlines()[-1] == "[]", result.stdout
    lazy = "import eventsim.convert, eventsim.render, eventsim.tools; print(eventsim.convert.convert_sequence.__module__, eventsim.tools.find_sequences.__module__)"
    result = subprocess.run([sys.executable, "-c", lazy], capture_output=True, text=True)
    assert result.stdout.split() == ["eventsim.convert.sequence", "eventsim.tools.dataset"], result.stderr


def test_the_registry_serves_exactly_the_listed_names():
    from ramnet.names import MODEL_NAMES
    from ramnet.registry import MODELS

    assert tuple(MODELS) == MODEL_NAMES


def test_scenes_errors_are_eventsims_user_errors():
    """The very classes of scenes.errors, reported by the command line as one line and exit status 2."""
    import scenes.errors
    from eventsim import errors
    from eventsim.cli import main

    assert errors.SceneError is scenes.errors.SceneError and errors.ScenesError in errors.USER_ERRORS

    @click.group(cls=type(main))
    def group() -> None:
        pass

    @group.command()
    def world() -> None:
        raise scenes.errors.SceneConfigError("camera width 0: must be >= 1")

    @group.command()
    def bug() -> None:
        raise RuntimeError("an unexpected failure")

    result = CliRunner().invoke(group, ["world"])
    assert (result.exit_code, result.output) == (2, "error: camera width 0: must be >= 1\n")
    result = CliRunner().invoke(group, ["bug"])
    # A bug is one line too, saying it is one (`eventsim --debug` shows the traceback).
    assert result.exit_code == 1 and "internal error (RuntimeError: an unexpected failure); this is a bug in eventsim" in result.output

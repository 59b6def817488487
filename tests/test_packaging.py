"""The wheel installs only the `dexray` import root, and every module imports from it."""

import subprocess
import sys
import sysconfig
import venv
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ["cluster", "actors", "learners", "planners", "assets"]


def _packages_on_disk() -> set[str]:
    found = set()
    for folder in FOLDERS:
        for init in (ROOT / folder).rglob("__init__.py"):
            rel = init.parent.relative_to(ROOT)
            found.add("dexray." + ".".join(rel.parts))
    return found


def test_pyproject_lists_every_package():
    import tomllib

    listed = set(tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]["packages"])
    assert listed == _packages_on_disk()


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "wheel",
            "--no-deps",
            "--no-build-isolation",
            "-q",
            "-w",
            str(out),
            str(ROOT),
        ],
        check=True,
    )
    return next(out.glob("dexray-*.whl"))


def test_wheel_claims_no_generic_top_level_names(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    tops = {n.split("/")[0] for n in names}
    assert tops == {"dexray", next(t for t in tops if t.endswith(".dist-info"))}
    assert "dexray/tests" not in {n.rsplit("/", 1)[0] for n in names}
    modules = {n for n in names if n.endswith(".py")}
    for pkg in _packages_on_disk():
        assert pkg.replace(".", "/") + "/__init__.py" in modules


def test_every_module_imports_from_the_wheel_in_a_fresh_venv(wheel, tmp_path):
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True).create(env_dir)
    py = env_dir / "bin" / "python"
    subprocess.run([py, "-m", "pip", "install", "-q", "--no-deps", "--no-index", str(wheel)], check=True)
    # third-party dependencies come from this interpreter's site-packages, on PYTHONPATH so that
    # its .pth files (the editable install's finder among them) are not processed
    deps = sysconfig.get_paths()["purelib"]
    code = (
        "import importlib, pkgutil, dexray, dexray.cluster\n"
        "assert 'site-packages' in dexray.cluster.__file__ and '/venv/' in dexray.cluster.__file__\n"
        f"pkgs = [importlib.import_module('dexray.' + p) for p in {FOLDERS}]\n"
        "mods = [m.name for p in pkgs for m in pkgutil.walk_packages(p.__path__, p.__name__ + '.')]\n"
        "[importlib.import_module(m) for m in mods]\n"
        "print(len(mods))\n"
    )
    run = subprocess.run(
        [py, "-c", code], env={"PYTHONPATH": deps, "PATH": "/usr/bin:/bin"}, capture_output=True, text=True
    )
    assert run.returncode == 0, run.stderr
    assert int(run.stdout.strip()) >= 10
    cli = subprocess.run(
        [env_dir / "bin" / "dexray", "--version"], env={"PYTHONPATH": deps}, capture_output=True, text=True
    )
    assert cli.stdout.strip().startswith("dexray ")

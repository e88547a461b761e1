"""A non-editable `pip install .` works: the installed package (not this source tree)
finds its bundled robots/ catalogue and the `pinddp` console script solves a task.

Fast and offline: the wheel is built without build isolation when hatchling is importable
(the `test` extra installs it) and installed with --no-deps into a fresh venv that sees
this interpreter's site-packages (pinocchio & co.) through a .pth file.
"""
from __future__ import annotations

import importlib.util
import json
import os
import pathlib
import site
import subprocess
import sys
import sysconfig

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
pytestmark = pytest.mark.install


def run(cmd, **kw):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "PYTHONHOME", "VIRTUAL_ENV")}
    return subprocess.run([str(c) for c in cmd], capture_output=True, text=True, env=env, timeout=600, **kw)


@pytest.fixture(scope="module")
def venv(tmp_path_factory):
    base = tmp_path_factory.mktemp("install")
    env_dir = base / "venv"
    r = run([sys.executable, "-m", "venv", "--without-pip", env_dir])
    assert r.returncode == 0, r.stderr
    py = env_dir / "bin" / "python"
    child_site = run([py, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"]).stdout.strip()
    parent = [p for p in site.getsitepackages() + [sysconfig.get_paths()["purelib"]] if os.path.isdir(p)]
    # addsitedir (not a bare path) so that the parent's own .pth files (cmeel's pinocchio) run;
    # appended after the venv's site-packages, so the installed pinddp shadows any other one
    lines = [f"import site; site.addsitedir({p!r})" for p in dict.fromkeys(parent)]
    (pathlib.Path(child_site) / "_parent_site.pth").write_text("\n".join(lines) + "\n")
    flags = ["--no-deps", "--no-index"] if importlib.util.find_spec("hatchling") else ["--no-deps"]
    if importlib.util.find_spec("hatchling"):
        flags.append("--no-build-isolation")
    r = run([py, "-m", "pip", "install", "--quiet", *flags, ROOT], cwd=base)
    assert r.returncode == 0, r.stdout + r.stderr
    return env_dir


def test_installed_package_is_not_the_source_tree(venv, tmp_path):
    r = run([venv / "bin" / "python", "-c",
             "import pinddp, pinddp.tasks.catalogue as r; print(pinddp.__file__); print(r.catalogue_dir())"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    module, catalogue = r.stdout.split()
    assert pathlib.Path(module).is_relative_to(venv) and not pathlib.Path(module).is_relative_to(ROOT)
    assert pathlib.Path(catalogue) == pathlib.Path(module).parent / "robots"
    assert sorted(p.name for p in pathlib.Path(catalogue).glob("*.toml")) == sorted(
        p.name for p in (ROOT / "robots").glob("*.toml"))
    # only the catalogue ships: not the generator script, its survey data or caches
    assert not [p.name for p in pathlib.Path(catalogue).iterdir() if p.name.startswith(("_", "."))]


def test_console_script_lists_robots_and_solves_panda(venv, tmp_path):
    exe = venv / "bin" / "pinddp"
    assert exe.is_file()
    r = run([exe, "robots"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == sorted(p.stem for p in (ROOT / "robots").glob("*.toml") if not p.stem.startswith("_"))
    r = run([exe, "solve", "panda", "--quiet", "--json", "out.json"], cwd=tmp_path)
    assert r.returncode == 0, r.stderr
    doc = json.loads((tmp_path / "out.json").read_text())
    assert doc["converged"] is True and doc["robot"] == "panda"
    r = run([venv / "bin" / "python", "-m", "pinddp", "solve", "no_such_robot"], cwd=tmp_path)
    assert r.returncode == 2 and r.stderr.startswith("pinddp: error: unknown task 'no_such_robot'")

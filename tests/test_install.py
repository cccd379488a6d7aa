"""The package installs as a wheel and works from there: outside the checkout, without its data/ folder.

The wheel goes into a fresh venv with ``--no-deps``; the venv sees the pinned packages of the test
environment through a ``.pth`` line (installing torch and the rest again would pull gigabytes), but not
the checkout: every command runs in a temporary folder, and the test asserts where ``dr2_lite`` came from.
"""
import os
import shutil
import subprocess
import sys
import sysconfig
import venv
import zipfile
from importlib import metadata
from pathlib import Path

import pytest
from packaging.requirements import Requirement

from dr2_lite.catalogue import SHIPPED_SEED

ROOT = Path(__file__).resolve().parents[1]


def _run(*command, cwd, check=True):
    env = {k: v for k, v in os.environ.items() if k not in ("PYTHONPATH", "VIRTUAL_ENV")}
    result = subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=600,
                            env={**env, "OMP_NUM_THREADS": "1", "MPLBACKEND": "Agg"})
    if check and result.returncode != 0:
        raise AssertionError(f"{' '.join(map(str, command))}: exit {result.returncode}\n{result.stdout}\n{result.stderr}")
    return result


@pytest.fixture(scope="module")
def installed(tmp_path_factory):
    """``(python of a fresh venv holding the dr2_lite wheel, the wheel, a scratch folder)``."""
    tmp = tmp_path_factory.mktemp("install")
    src = tmp / "src"  # build from a copy: an in-tree build would leave build/ in the checkout
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "dr2_lite", src / "dr2_lite", ignore=shutil.ignore_patterns("__pycache__"))
    _run(sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q", "-w", str(tmp / "dist"),
         str(src), cwd=tmp)
    wheel = next((tmp / "dist").glob("dr2_lite-*.whl"))
    venv.EnvBuilder(with_pip=True).create(tmp / "venv")
    python = tmp / "venv" / "bin" / "python"
    site = Path(_run(python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])", cwd=tmp).stdout.strip())
    (site / "pinned_env.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")  # the pins, not the checkout
    _run(python, "-m", "pip", "install", "--no-deps", "-q", "--disable-pip-version-check", str(wheel), cwd=tmp)
    work = tmp / "work"
    work.mkdir()
    return python, wheel, work


def test_the_wheel_carries_the_paper_tables_and_real_metadata(installed):
    _, wheel, _ = installed
    names = zipfile.ZipFile(wheel).namelist()
    assert {f"dr2_lite/data/paper/{t}.csv" for t in ("dmc", "atari100k", "dmcgb")} <= set(names)
    text = zipfile.ZipFile(wheel).read(next(n for n in names if n.endswith(".dist-info/METADATA"))).decode()
    requires = [Requirement(line.split(":", 1)[1].strip()) for line in text.splitlines() if line.startswith("Requires-Dist:")]
    core = [r for r in requires if r.marker is None]
    assert "Requires-Python: >=3.11" in text and len(core) >= 10
    for req in core:  # every declared dependency is one the pinned environment satisfies
        assert req.specifier.contains(metadata.version(req.name), prereleases=True), (req, metadata.version(req.name))
    extras = {r.marker and str(r.marker) for r in requires if r.marker is not None}
    assert any("notebooks" in e for e in extras) and any("dev" in e for e in extras)


def test_installed_package_lists_tasks_trains_and_reads_the_paper(installed):
    python, _, work = installed
    where = _run(python, "-c", "import dr2_lite; print(dr2_lite.__file__)", cwd=work).stdout.strip()
    assert "venv" in where and not where.startswith(str(ROOT))  # the wheel's copy, not the checkout
    assert "cartpole_swingup" in _run(python, "-m", "dr2_lite", "tasks", cwd=work).stdout
    rows = _run(python, "-c", "import dr2_lite as dr2; print(len(dr2.paper_table('dmc')))", cwd=work).stdout
    assert int(rows) > 0
    _run(python, "-m", "dr2_lite", "train", "--budget", "ci", "--task", "cartpole_swingup-states+noise2",
         "--env-steps", "1000", "--no-progress", "--out", "run", cwd=work)
    assert (work / "run" / "status.json").exists() and (work / "run" / "eval.csv").exists()


def test_the_installed_wheel_loads_a_shipped_agent_outside_the_checkout(installed):
    """Issue 53: the shipped agents are package data (``dr2_lite/data/agents``), so an installed user's
    ``shipped_agent`` loads one in seconds instead of falling back to hours of training."""
    python, wheel, work = installed
    names = set(zipfile.ZipFile(wheel).namelist())
    for variant in ("base", "dr2"):
        folder = f"dr2_lite/data/agents/sac-{variant}/cartpole_swingup/seed{SHIPPED_SEED}"
        assert {f"{folder}/{name}" for name in ("policy.pt", "policy.pt.json", "eval.csv", "train.csv",
                                                "config.json", "status.json")} <= names
    code = ("from dr2_lite.catalogue import AGENTS_DIR, shipped_agent; a = shipped_agent('dr2'); "
            "print(AGENTS_DIR); print(a.run_dir); print(a.shipped, a.train_config.variant, a.provenance['policy_sha256'])")
    agents_dir, run_dir, summary = _run(python, "-c", code, cwd=work).stdout.split("\n")[:3]
    assert "venv" in agents_dir and not agents_dir.startswith(str(ROOT))  # the wheel's copy, not the checkout
    assert run_dir.startswith(agents_dir) and summary.startswith("True dr2 ")

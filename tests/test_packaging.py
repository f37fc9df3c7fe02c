"""The installed names cannot collide: the wheel (not an editable install) puts ``envs/`` and
``conf/`` under ``optionrl_envs`` and ``optionrl.conf``, and the apps and ``gymnasium.make`` work
from a directory whose own ``envs/`` and ``conf/`` packages would otherwise shadow them."""

import shutil
import subprocess
import sys
import sysconfig
import venv
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]

GYM_CHECK = """
import gymnasium, optionrl_envs.tasks, optionrl.conf, envs, conf
env = gymnasium.make("optionrl/SoftSnakeGoal-v0", curriculum="quick")
obs, _ = env.reset(seed=0)
assert env.observation_space.contains(obs)
print("OK", envs.MARK, conf.MARK, optionrl_envs.tasks.__file__)
"""


@pytest.fixture(scope="module")
def wheel_venv(tmp_path_factory):
    """A fresh venv with the optionrl wheel installed (dependencies from this venv)."""
    root = tmp_path_factory.mktemp("wheel")
    source = root / "source"  # a copy, so that the build leaves nothing in the repository
    for name in ("pyproject.toml", "README.md"):
        (source / name).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(REPO / name, source / name)
    for name in ("optionrl", "envs", "conf"):
        shutil.copytree(REPO / name, source / name, ignore=shutil.ignore_patterns("__pycache__"))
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
            str(root / "dist"),
            str(source),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    wheel = next((root / "dist").glob("optionrl-*.whl"))
    venv.create(root / "venv", with_pip=False)
    python = root / "venv" / "bin" / "python"
    site = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
        check=True,
        capture_output=True,
        text=True,
    ).stdout.strip()
    # the dependencies come from this venv; its editable optionrl finder is not loaded (a path
    # in a .pth file is appended to sys.path, its own .pth files are not processed)
    Path(site, "deps.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    subprocess.run(
        [
            sys.executable,
            "-m",
            "pip",
            "--python",
            str(python),
            "install",
            "--no-deps",
            "-q",
            str(wheel),
        ],
        check=True,
        capture_output=True,
        timeout=300,
    )
    return root / "venv" / "bin"


@pytest.fixture
def shadowing_dir(tmp_path):
    """A user's project with its own ``envs`` and ``conf`` packages."""
    for name in ("envs", "conf"):
        (tmp_path / name).mkdir()
        (tmp_path / name / "__init__.py").write_text(f"MARK = 'users_{name}'\n")
    return tmp_path


def test_wheel_installs_namespaced_packages(wheel_venv):
    site = Path(
        subprocess.run(
            [wheel_venv / "python", "-c", "import optionrl; print(optionrl.__file__)"],
            cwd=wheel_venv,
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    ).parents[1]
    assert (site / "optionrl_envs" / "tasks" / "snake_goal.py").is_file()
    assert (site / "optionrl" / "conf" / "train.yaml").is_file()
    assert (site / "optionrl" / "conf" / "experiment" / "snake_quick.yaml").is_file()
    assert not (site / "envs").exists() and not (site / "conf").exists()


def test_gymnasium_make_beside_a_users_envs_and_conf(wheel_venv, shadowing_dir):
    result = subprocess.run(
        [wheel_venv / "python", "-c", GYM_CHECK],
        cwd=shadowing_dir,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "OK users_envs users_conf" in result.stdout
    assert str(REPO) not in result.stdout  # the installed copy, not the repository


def test_train_app_beside_a_users_envs_and_conf(wheel_venv, shadowing_dir):
    run_dir = shadowing_dir / "run"
    result = subprocess.run(
        [wheel_venv / "optionrl-train", "experiment=tiny", "eval.every=0", f"run_dir={run_dir}"],
        cwd=shadowing_dir,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert (run_dir / "checkpoints" / "last.pt").is_file()

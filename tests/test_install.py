"""granflow as users install it: the sdist, a wheel built from it, and that wheel run from
outside the source tree. An editable install hides a package missing from the wheel; these
tests do not."""

from __future__ import annotations

import os
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: import name -> source folder (as setup.py maps them)
ROOTS = {"granflow": "granflow", "granflow/decks": "decks", "granflow/postproc": "postproc",
         "granflow/validation": "validation", "granflow/wall_meshes": "wall_meshes",
         "granflow/sweeps": "sweeps"}

pytest.importorskip("build")


@pytest.fixture(scope="module")
def built(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, str]:
    """(the wheel, the build's output): sdist first, then the wheel from the sdist."""
    out = tmp_path_factory.mktemp("dist")
    proc = subprocess.run([sys.executable, "-m", "build", "--outdir", str(out), str(ROOT)],
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    (wheel,) = out.glob("granflow-*.whl")
    return wheel, proc.stdout + proc.stderr


def _source_files() -> dict[str, Path]:
    """Every file the wheel must hold: each .py and data file under the source folders."""
    want = {}
    for name, folder in ROOTS.items():
        for f in (ROOT / folder).rglob("*"):
            if f.is_file() and "__pycache__" not in f.parts and (
                    f.suffix in (".py", ".j2", ".toml") or f.name == "README.md"):
                want[f"{name}/{f.relative_to(ROOT / folder).as_posix()}"] = f
    return want


def test_wheel_holds_every_module_and_data_file(built: tuple[Path, str]) -> None:
    wheel, _ = built
    names = set(zipfile.ZipFile(wheel).namelist())
    missing = sorted(set(_source_files()) - names)
    assert not missing, f"not in the wheel: {missing}"
    assert "granflow/campaign/sweep.py" in names
    assert any(n.endswith(".dist-info/licenses/LICENSE") for n in names)


def test_build_warns_of_no_ignored_package(built: tuple[Path, str]) -> None:
    assert "would be ignored" not in built[1]


def test_license_file_matches_pyproject() -> None:
    text = (ROOT / "LICENSE").read_text()
    assert "GNU GENERAL PUBLIC LICENSE" in text and "Version 3" in text
    assert 'license = "GPL-3.0-or-later"' in (ROOT / "pyproject.toml").read_text()


@pytest.mark.engine
def test_installed_wheel_runs_from_outside_the_tree(built: tuple[Path, str], tmp_path: Path) -> None:
    """The wheel's files alone (installed with --target, first on the path) run the commands
    a new user runs first; the run directory it writes is complete."""
    wheel, _ = built
    target = tmp_path / "site"
    subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--target",
                    str(target), str(wheel)], check=True, timeout=300)
    env = {**os.environ, "PYTHONPATH": str(target)}
    work = tmp_path / "elsewhere"
    work.mkdir()

    def granflow(*args: str) -> str:
        code = "import sys, granflow.cli as c; assert c.__file__.startswith(sys.argv[1]); " \
               "sys.argv[1:2] = []; sys.exit(c.main())"
        proc = subprocess.run([sys.executable, "-c", code, str(target), *args], cwd=work, env=env,
                              capture_output=True, text=True, timeout=300)
        assert proc.returncode == 0, (args, proc.stdout, proc.stderr)
        return proc.stdout

    version = granflow("--version")
    assert version.startswith("granflow ") and "lammps" in version
    assert "ssh-open" in granflow("experiments")
    granflow("new", "ssh-open", "-o", "X")
    assert {"params.json", "in.lammps", "experiment.toml"} <= {p.name for p in (work / "X").iterdir()}
    assert "newton-column-en-N" in granflow("sweep", "--list")
    granflow("sweep", "--example", "newton-column-en-N", "-o", "campaign")
    assert (work / "campaign" / "campaign.json").is_file()
    out = granflow("validate", "--engine", "lammps", "collision")
    assert "0 failed" in out


def test_top_level_help_lists_every_subcommand() -> None:
    from granflow.cli import build_parser

    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command")
    text = parser.format_help()
    for name in sub.choices:
        assert f"    {name}" in text, name
    assert len(sub.choices) >= 12

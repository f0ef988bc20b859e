"""The Makefile's install recipe, as make would run it (`make -n`, into a venv that does not exist)."""
import shlex
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _install_commands(tmp_path, *variables):
    p = subprocess.run(["make", "-n", "install", f"VENV={tmp_path / 'venv'}", *variables], cwd=ROOT,
                       capture_output=True, text=True, check=False)
    assert p.returncode == 0, p.stderr
    return [line for line in p.stdout.splitlines() if not line.startswith("#")]


def test_torch_with_an_index_url_reaches_pip_as_separate_arguments(tmp_path):
    # The README's GPU install: one quoted word would make pip look for a file of that name.
    url = "https://download.pytorch.org/whl/cu126"
    lines = _install_commands(tmp_path, f"TORCH=torch==2.13.0 --index-url {url}")
    torch_line = next(line for line in lines if "torch==" in line)
    assert shlex.split(torch_line)[-3:] == ["torch==2.13.0", "--index-url", url]


def test_the_package_is_installed_after_torch_with_pip_as_uvs_fallback(tmp_path):
    lines = _install_commands(tmp_path)
    torch_at = next(i for i, line in enumerate(lines) if "pip install -q torch==2.13.0" in line)
    package_at = next(i for i, line in enumerate(lines) if '-e ".[dev]"' in line)
    assert torch_at < package_at  # torch first: the package's torch>=2.4 then takes no CUDA build
    assert "|| " + str(tmp_path / "venv" / "bin" / "python") + ' -m pip install -q -e ".[dev]"' in " ".join(lines)

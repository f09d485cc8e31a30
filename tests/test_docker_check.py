"""docker/check.sh without a Docker engine: its syntax, its arguments, its lint."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "docker" / "check.sh"


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=60)


def test_syntax_and_help():
    assert subprocess.run(["bash", "-n", str(SCRIPT)]).returncode == 0
    proc = _run("--help")
    assert proc.returncode == 0 and "--torch-wheel" in proc.stdout and "--dry-run" in proc.stdout


def test_bad_arguments_exit_2_with_a_message(tmp_path):
    missing = tmp_path / "torch.whl"
    proc = _run("--torch-wheel", str(missing), "--dry-run")
    assert proc.returncode == 2 and f"torch wheel not found: {missing}" in proc.stderr
    proc = _run("--no-such-option")
    assert proc.returncode == 2 and "unknown option --no-such-option" in proc.stderr


@pytest.mark.skipif(shutil.which("shellcheck") is None, reason="shellcheck is not installed")
def test_shellcheck_is_clean():
    proc = subprocess.run(["shellcheck", str(SCRIPT)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout


def _apt_mirror(root: Path) -> subprocess.CompletedProcess:
    """The script's apt_mirror function alone, under the script's own strict mode."""
    text = SCRIPT.read_text()
    start = text.index("apt_mirror() {")
    function = text[start:text.index("\n}\n", start) + 3]
    return subprocess.run(["bash", "-c", f"set -Eeuo pipefail\n{function}\napt_mirror {root}\necho rc=$?"],
                          capture_output=True, text=True, timeout=30)


def test_apt_mirror_survives_missing_source_files(tmp_path):
    # deb822 sources only, no sources.list (as on this machine): the non-security mirror.
    (tmp_path / "sources.list.d").mkdir()
    (tmp_path / "sources.list.d" / "debian.sources").write_text(
        "Types: deb\nURIs: http://deb.example.org/debian\nSuites: bookworm\n\n"
        "Types: deb\nURIs: http://deb.example.org/debian-security\nSuites: bookworm-security\n")
    proc = _apt_mirror(tmp_path)
    assert proc.stdout.split() == ["http://deb.example.org/debian", "rc=0"], proc.stderr
    # The one-line format only.
    one_line = tmp_path / "one-line"
    one_line.mkdir()
    (one_line / "sources.list").write_text("deb http://security.example.org/debian-security bookworm main\n"
                                           "deb http://mirror.example.org/debian bookworm main\n")
    assert _apt_mirror(one_line).stdout.split() == ["http://mirror.example.org/debian", "rc=0"]
    # No sources at all: an empty answer (the script then uses deb.debian.org), not an exit.
    empty = tmp_path / "empty"
    empty.mkdir()
    proc = _apt_mirror(empty)
    assert proc.returncode == 0 and proc.stdout.split() == ["rc=0"], proc.stderr

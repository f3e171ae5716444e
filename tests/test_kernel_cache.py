"""numba's cache of the kernels follows all their sources (coolingtower_env.utils.kernel_cache): a kernel that
inlines another file's functions never runs a stale copy of them after that file's edit."""

from __future__ import annotations

import os
import re
import subprocess
import sys

import numba

from coolingtower_env.utils.kernel_cache import KERNEL_SOURCES, ROOT, configure_kernel_cache, kernel_cache_dir


def test_every_file_with_a_cached_kernel_is_a_kernel_source():
    packages = [ROOT / name for name in ("coolingtower_env", "surrogates", "agents", "coolingtower")]
    cached = {path.relative_to(ROOT).as_posix() for package in packages for path in package.rglob("*.py")
              if re.search(r"cache\s*=\s*True", path.read_text())}
    assert cached == set(KERNEL_SOURCES)


def test_the_directory_changes_with_the_content_of_any_source(tmp_path):
    package = tmp_path / "pkg" / "tower"
    package.mkdir(parents=True)
    physics, faults = package / "physics.py", package / "faults.py"
    physics.write_text("A = 1\n")
    faults.write_text("from physics import A\n")
    first = kernel_cache_dir([physics, faults])
    assert first.parent == tmp_path / "pkg" / "__pycache__" and re.fullmatch(r"numba-[0-9a-f]{16}", first.name)
    assert kernel_cache_dir([physics, faults]) == first
    physics.write_text("A = 2\n")  # the edit of one file moves the cache of both
    assert kernel_cache_dir([physics, faults]) != first


def test_the_users_cache_dir_wins_and_an_inherited_one_of_ours_is_renewed(monkeypatch, tmp_path):
    ours = kernel_cache_dir(ROOT / source for source in KERNEL_SOURCES)
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "mine"))
    configure_kernel_cache()
    assert os.environ["NUMBA_CACHE_DIR"] == str(tmp_path / "mine") and numba.config.CACHE_DIR == ""
    # a worker inherits the parent's value: when it is ours, the hash of the code at hand decides
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(ours.parent / "numba-0123456789abcdef"))
    configure_kernel_cache()
    assert os.environ["NUMBA_CACHE_DIR"] == str(ours) == numba.config.CACHE_DIR
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    monkeypatch.setattr(numba.config, "CACHE_DIR", "")
    configure_kernel_cache()
    assert os.environ["NUMBA_CACHE_DIR"] == str(ours) == numba.config.CACHE_DIR


def test_a_fresh_interpreter_caches_the_kernels_of_every_file_under_the_hash():
    script = ("import numba, os\n"
              "from coolingtower_env.tower import physics\n"
              "from coolingtower_env.plant import faults\n"
              "kernels = [physics.physics_step] + [getattr(faults, name) for name in dir(faults)\n"
              "           if isinstance(getattr(faults, name), numba.core.registry.CPUDispatcher)]\n"
              "print(os.environ['NUMBA_CACHE_DIR'])\n"
              "print(len(kernels), *{kernel._cache._cache_path.split(os.sep)[-2] for kernel in kernels})\n")
    env = {key: value for key, value in os.environ.items() if key != "NUMBA_CACHE_DIR"}
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, check=True,
                         cwd=ROOT).stdout.split("\n")
    ours = kernel_cache_dir(ROOT / source for source in KERNEL_SOURCES)
    assert out[0] == str(ours)
    count, *directories = out[1].split()
    assert int(count) > 1 and directories == [ours.name], out

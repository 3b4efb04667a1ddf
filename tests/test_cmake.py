"""generated/c/CMakeLists.txt: a firmware drop-in, built here for the host with CMake."""
from __future__ import annotations

import shutil
import subprocess

import pytest


@pytest.mark.skipif(shutil.which("cmake") is None, reason="cmake is not installed (Debian package cmake)")
@pytest.mark.parametrize("use_float, precision", [("OFF", "double"), ("ON", "float32")])
def test_cmake_builds_the_static_libraries_and_the_example(repo, tmp_path, use_float, precision):
    build = tmp_path / "build"
    cfg = subprocess.run(["cmake", "-S", str(repo / "generated" / "c"), "-B", str(build),
                          f"-DWMR_USE_FLOAT={use_float}", "-DWMR_STRICT=ON"], capture_output=True, text=True)
    assert cfg.returncode == 0, cfg.stdout + cfg.stderr
    proc = subprocess.run(["cmake", "--build", str(build)], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for lib in ("wmr_controller", "wmr_estimator", "wmr_plant"):
        assert (build / f"lib{lib}.a").is_file()
    run = subprocess.run([str(build / "wmr_example")], capture_output=True, text=True, timeout=30)
    assert run.returncode == 0 and f"lab sensors, {precision}:" in run.stdout and run.stdout.rstrip().endswith("\nPASS"), run.stdout

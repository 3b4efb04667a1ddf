"""A tuned file becomes firmware like any configuration: generate --config bakes it, PIL runs it on the target."""
from __future__ import annotations

import json

import pytest

pytest.importorskip("optuna")

from wmr_codegen.pil.toolchain import DEBIAN_PACKAGES, missing_tools  # noqa: E402


@pytest.mark.slow
@pytest.mark.skipif(bool(missing_tools()), reason=f"{', '.join(missing_tools())} missing (Debian packages {DEBIAN_PACKAGES})")
def test_a_tuned_file_generates_firmware_whose_constants_are_its_values_and_runs_in_pil(tmp_path):
    import dataclasses

    from test_tune import SMALL

    from wmr_codegen.cli import main
    from wmr_codegen.controller.config import load_config
    from wmr_codegen.controller.robot import for_robot
    from wmr_codegen.model import Model
    from wmr_codegen.tune import tune

    out = tmp_path / "t"
    tune(dataclasses.replace(SMALL, trials=4), out, progress=False, say=lambda *_: None, certify=False)
    tuned = out / "tuned.toml"
    fw = tmp_path / "fw"
    assert main(["generate", "--config", str(tuned), "--out", str(fw), "--quiet"]) == 0
    cfg = for_robot(load_config(tuned), Model.load(fw))
    # the firmware is built with the tuned numbers as its constants (the C keeps no run-time knobs)
    manifest = json.loads((fw / "manifest.json").read_text())
    assert manifest["config"] == json.loads(json.dumps(cfg.to_dict()))
    # 1 s is Example 1's transient: the run is judged (0 ok, 3 does not track yet), never refused or stopped
    assert main(["pil", "--model", str(fw), "--config", str(tuned), "--scenario", "example1", "--duration", "1",
                 "--out", str(tmp_path / "pil")]) in (0, 3)
    summary = json.loads((tmp_path / "pil" / "pil" / "summary.json").read_text())
    assert summary["max_rel_diff_vs_host_float"] <= 1e-4

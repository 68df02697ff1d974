"""`workbench demo`: the headless pipeline runs end to end and writes what it promises."""
from __future__ import annotations

import json

import pytest

from workbench.cli import main

pytestmark = pytest.mark.xdist_group("demo")


# three levels, one short step each: the pipeline's every stage at a fraction of the standard
# protocol's cost (`make demo` runs the standard one)
SHORT_PROTOCOL = """name = "demo-short"
sample_rate_Hz = 1000.0
ramp_s = 0.3
[defaults]
frequency_Hz = 2.0
amplitude_m = 0.01
duration_s = 1.5
settle_s = 0.5
""" + "".join(f"[[steps]]\ncurrent_A = {c}\n" for c in (0.0, 0.5, 1.0))


def test_demo_pipeline_writes_session_fit_plots_and_ride(tmp_path):
    out = tmp_path / "demo"
    protocol = tmp_path / "short.toml"
    protocol.write_text(SHORT_PROTOCOL)
    assert main(["demo", "--out", str(out), "--skip-diagnosis", "--protocol", str(protocol)]) == 0
    assert (out / "session" / "samples.parquet").is_file()
    fit = json.loads((out / "fit.json").read_text())
    assert fit["format"] == "damper-workbench-fit/1" and len(fit["levels"]) == 3
    assert sorted(p.name for p in (out / "plots").glob("force_vs_*_0p5A.png")) == [
        "force_vs_displacement_0p5A.png", "force_vs_time_0p5A.png", "force_vs_velocity_0p5A.png"]
    ride = json.loads((out / "ride.json").read_text())
    assert "head" in json.dumps(ride)
    assert list((out / "ride").glob("*.png"))


def test_demo_refuses_to_replace_a_foreign_folder(tmp_path, capsys):
    (tmp_path / "precious.txt").write_text("keep me")
    assert main(["demo", "--out", str(tmp_path)]) == 2
    assert (tmp_path / "precious.txt").read_text() == "keep me"
    assert "not an earlier demo output" in capsys.readouterr().err

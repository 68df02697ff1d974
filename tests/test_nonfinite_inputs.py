"""Nothing non-finite or physically impossible gets in, and no NaN/inf gets out.

Fit files are validated on load (every reader: evaluate, plot, diagnose --fit, simulate
--damper); CLI numbers, road specs and control commands are checked before any work; import
refuses currents beyond ±20 A; JSON output is strict JSON; a fit with R² ≤ 0 says so. Each case
runs `workbench.cli.main` and checks exit code 2, one stderr line without a traceback, and the
session's files byte for byte. The property test tries 200 malformed fit files (hypothesis,
`max_examples=200`).
"""
from __future__ import annotations

import contextlib
import io
import json
import math
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from test_data_integrity import digest, refused, samples  # tests/ is on sys.path

from fits.estimation.fit import FitResult, LevelFit
from fits.estimation.fitfile import LEVEL_BOUNDS, FitFileError, load_damper
from fits.spencer import parameters as spencer
from sessions.store import write_session
from workbench.cli import main

pytestmark = pytest.mark.xdist_group("sessions")

LEVELS = (0.0, 1.0)


def good_fit() -> dict:
    truth = spencer.sim_rig_damper()
    return {"format": "damper-workbench-fit/1", "mode": "per_level", "session_id": "s",
            "levels": [{"current_A": c, "params": truth.at(c).to_dict(), "stderr": {},
                        "rmse_N": 1.0, "nrmse": 0.01, "r2": 0.99, "validation": {},
                        "warnings": []} for c in LEVELS],
            "global": None, "eta_1_s": 100.0, "effects": {}, "metrics": {"n_params": 16},
            "validation": {}, "warnings": []}


def strict_json(text: str):
    """json.loads that refuses NaN and Infinity (what every other JSON reader does)."""
    def refuse(name):
        raise ValueError(f"{name} is not JSON")
    return json.loads(text, parse_constant=refuse)


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("nonfinite")
    write_session(root / "S", samples(), {"source": "test"})
    return root


@pytest.fixture
def S(base, tmp_path):
    shutil.copytree(base / "S", tmp_path / "S")
    return tmp_path / "S", digest(tmp_path / "S")


def write(path: Path, data) -> Path:
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


# --- 4. fit files ---------------------------------------------------------------------------------

def _set(level: int, name: str, value):
    def change(d):
        d["levels"][level]["params"][name] = value
    return change


FIT_CASES = [
    (_set(0, "c0", float("nan")), ["level 1 (0 A)", "c0", "not a finite number"]),
    (_set(1, "n", -3), ["level 2 (1 A)", "n = -3", "≥ 1"]),
    (_set(0, "c0", -1e6), ["level 1 (0 A)", "c0 = -1e+06", "≥ 0"]),
    (_set(1, "alpha", 1e300), ["level 2 (1 A)", "alpha", "≤"]),
    (_set(0, "beta", "big"), ["level 1 (0 A)", "beta", "not a number"]),
    (_set(0, "gamma", None), ["level 1 (0 A)", "gamma", "missing"]),
    (_set(1, "A", 0.0), ["level 2 (1 A)", "A = 0", "above 0"]),
    (lambda d: d["levels"][0]["params"].pop("k0"), ["level 1 (0 A)", "k0 is missing"]),
    (lambda d: d["levels"][1].__setitem__("current_A", 1e9), ["level 2", "current_A", "≤ 20"]),
    (lambda d: d.__setitem__("eta_1_s", -5.0), ["eta_1_s", "above 0"]),
    (lambda d: d.__setitem__("effects", {"fluid_inertia": {"mass_kg": float("inf")}}),
     ["effect fluid_inertia", "mass_kg", "not a finite number"]),
    (lambda d: d.__setitem__("effects", {"magic": {}}), ["unknown effect 'magic'"]),
    (lambda d: d["metrics"].__setitem__("rmse_N", float("nan")), ["metrics.rmse_N"]),
]


@pytest.mark.parametrize("change, words", FIT_CASES)
def test_bad_fit_file_is_one_line_for_every_reader(S, tmp_path, capsys, no_work, change, words):
    folder, before = S
    data = good_fit()
    change(data)
    bad = write(tmp_path / "bad.json", data)
    for argv in (["evaluate", folder, "--fit", bad],
                 ["plot", folder, "--fit", bad, "--out", tmp_path / "png"],
                 ["diagnose", folder, "--fit", bad],
                 ["simulate", "--damper", bad]):
        refused(capsys, argv, "bad.json", *words)
    with pytest.raises(FitFileError):
        load_damper(bad)
    with pytest.raises(FitFileError):
        FitResult.from_json(bad)
    assert digest(folder) == before and not (tmp_path / "png").exists()


def test_infinity_literal_and_global_law(tmp_path, capsys, no_work):
    text = json.dumps(good_fit()).replace('"eta_1_s": 100.0', '"eta_1_s": Infinity')
    refused(capsys, ["simulate", "--damper", write(tmp_path / "inf.json", text)], "eta_1_s")
    g = good_fit()
    g["mode"] = "global"
    g["global"] = spencer.sim_rig_damper().to_dict()
    g["global"]["c0a"], g["global"]["c0b"] = 100.0, -1000.0       # c0 < 0 at 1 A
    refused(capsys, ["simulate", "--damper", write(tmp_path / "g.json", g)],
            "global", "c0 = -900", "1 A")


def test_sound_fit_files_still_load(tmp_path):
    """The presets at the ends of their ranges and a workbench-shaped file pass."""
    for p, hi in ((spencer.sim_rig_damper(), 1.0), (spencer.spencer_1997(), 2.25),
                  (spencer.paper_table2(), 1.0)):
        d = good_fit()
        d["levels"] = [{"current_A": c, "params": p.at(c).to_dict()} for c in (0.0, hi)]
        model, _ = load_damper(write(tmp_path / "ok.json", d))
        assert isinstance(model, spencer.CurrentTable)
    d = good_fit()
    d["levels"][0]["params"]["k1"] = -1e-3           # the fitter allows k1 < 0 (and warns)
    d["levels"][0]["params"]["x0"] = 2e5             # x0 grows as k1 → 0; k1·x0 is bounded
    load_damper(write(tmp_path / "ok.json", d))


KEYS = list(spencer.LEVEL_PARAM_NAMES)
NONNEG = [k for k, (lo, _) in LEVEL_BOUNDS.items() if lo >= 0]


@st.composite
def broken_fit(draw):
    """(fit dict with one level parameter made unusable, level number, parameter name)."""
    data = good_fit()
    level = draw(st.integers(0, len(LEVELS) - 1))
    name = draw(st.sampled_from(KEYS))
    kinds = ["nan", "inf", "huge", "type", "missing"] + (["negative"] if name in NONNEG else [])
    kind = draw(st.sampled_from(kinds))
    params = data["levels"][level]["params"]
    if kind == "missing":
        params.pop(name)
    elif kind == "nan":
        params[name] = float("nan")
    elif kind == "inf":
        params[name] = draw(st.sampled_from([math.inf, -math.inf]))
    elif kind == "huge":
        params[name] = draw(st.floats(1e20, 1e300)) * draw(st.sampled_from([1, -1]))
        if name == "x0":                    # x0 is bounded through the force k1·x0
            params["k1"] = 1e4
    elif kind == "negative":
        params[name] = -draw(st.floats(1e-6, 1e12))
        if name == "A" and draw(st.booleans()):
            params[name] = 0.0
    else:
        params[name] = draw(st.one_of(st.text(max_size=5), st.booleans(), st.none(),
                                      st.lists(st.floats(), max_size=2),
                                      st.dictionaries(st.text(max_size=2), st.floats(),
                                                      max_size=1)))
    return data, level, name


@pytest.fixture(scope="module")
def fit_dir(tmp_path_factory):
    return tmp_path_factory.mktemp("fits")


@settings(max_examples=200, deadline=None,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])
@given(case=broken_fit())
def test_property_broken_fit_files_name_level_and_parameter(base, fit_dir, one_parser, case):
    """200 cases: evaluate exits 2 with one line naming the level and the parameter; the
    session stays byte-identical."""
    data, level, name = case
    before = digest(base / "S")
    path = fit_dir / "f.json"
    path.write_text(json.dumps(data))          # Python writes NaN/Infinity, as a user might
    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        rc = main(["evaluate", str(base / "S"), "--fit", str(path)])
    lines = err.getvalue().strip().splitlines()
    assert rc == 2 and len(lines) == 1 and "Traceback" not in err.getvalue(), err.getvalue()
    assert f"level {level + 1} ({LEVELS[level]:g} A)" in lines[0], lines[0]
    named = lines[0].split(": ", 3)[-1]
    assert (f"): {name} " in named or f"parameter {name} is missing" in named
            or (name == "x0" and "k1·x0" in named)), lines[0]
    assert digest(base / "S") == before


@pytest.fixture
def one_parser(monkeypatch):
    import workbench.cli as cli

    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)


# --- CLI numbers, roads, control --------------------------------------------------------------------

@pytest.mark.parametrize("argv, words", [
    (["simulate", "--road", "bump:height=nan"], ["height", "not a finite number"]),
    (["simulate", "--road", "bump:speed=inf"], ["speed", "not a finite number"]),
    (["simulate", "--road", "pothole:depth=-0.1"], ["depth_m"]),
    (["simulate", "--road", "sweep:amp=nan"], ["amp", "finite"]),
    (["simulate", "--road", "iso8608:C,gd0=nan"], ["gd0", "finite"]),
    (["simulate", "--road", "iso8608:C,duration=1e9"], ["duration_s_"]),
    (["simulate", "--control", "constant:1e9"], ["1e+09 A", "outside", "0–1 A"]),
    (["simulate", "--control", "constant:nan"], ["current", "finite"]),
    (["simulate", "--control", "constant:-3"], ["-3 A", "outside"]),
    (["simulate", "--control", "skyhook:gain=inf"], ["c_sky", "finite"]),
    (["simulate", "--sweep", "current=0,5"], ["5 A", "outside"]),
    (["simulate", "--sweep", "speed=1:inf:1"], ["--sweep"]),
    (["simulate", "--sweep", "speed=10,nan"], ["finite"]),
    (["simulate", "--dt", "nan"], ["--dt nan", "finite"]),
    (["simulate", "--duration", "inf"], ["--duration inf", "finite"]),
    (["simulate", "--set", "ks_N_m=nan"], ["ks_N_m", "finite"]),
    (["simulate", "--k1", "inf"], ["--k1"]),
    (["simulate", "--current-range", "0:nan"], ["--current-range"]),
    (["simulate", "--current-range", "0:1e9"], ["--current-range"]),
    (["fit", "{S}", "--holdout-fraction", "nan"], ["--holdout-fraction"]),
    (["plot", "{S}", "--fit", "{fit}", "--level", "nan", "--out", "{tmp}/p"], ["--level"]),
    (["import", "{csv}", "--out", "{tmp}/i", "--current", "nan"], ["--current", "finite"]),
    (["import", "{csv}", "--out", "{tmp}/i", "--current", "1e9"], ["±20 A"]),
])
def test_cli_numbers_are_checked_before_work(S, tmp_path, capsys, no_work, argv, words):
    folder, before = S
    fit = write(tmp_path / "fit.json", good_fit())
    csv = tmp_path / "m.csv"
    csv.write_text("time_s,displacement_mm,force_N\n0,0,1\n0.001,0.1,2\n0.002,0.2,3\n")
    args = [a.format(S=folder, fit=fit, tmp=tmp_path, csv=csv) for a in argv]
    refused(capsys, args, *words)
    assert digest(folder) == before
    assert not (tmp_path / "i").exists() and not (tmp_path / "p").exists()


def test_import_refuses_a_current_column_beyond_20_A(tmp_path, capsys):
    csv = tmp_path / "run.csv"
    rows = [f"{k / 1000},{0.1 * k},{k},{0.5 if k != 3 else 1e9}" for k in range(6)]
    csv.write_text("time_s,displacement_mm,force_N,current_A\n" + "\n".join(rows) + "\n")
    refused(capsys, ["import", csv, "--out", tmp_path / "s"], "run.csv, line 5", "1e+09 A",
            "±20 A")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.csv"]     # nothing written
    csv.write_text(csv.read_text().replace("1000000000.0", "0.5").replace("1e9", "0.5"))
    assert main(["import", str(csv), "--out", str(tmp_path / "s")]) == 0


# --- JSON out, R² ≤ 0 --------------------------------------------------------------------------------

def test_json_writer_turns_non_finite_into_null_with_one_warning(capsys):
    from workbench.commands._checks import json_text

    text = json_text({"a": float("nan"), "b": [1.0, np.float64("inf")], "c": np.arange(2)},
                     "fit")
    assert strict_json(text) == {"a": None, "b": [1.0, None], "c": [0, 1]}
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "2 value(s) not finite" in err[0] and "a, b[1]" in err[0]


def _fake_fit(r2: float, c0: float = 2100.0) -> FitResult:
    p = spencer.sim_rig_damper().at(0.0).to_dict()
    p["c0"] = c0
    lv = LevelFit(0.0, p, rmse_N=4e3, nrmse=1.5, r2=r2)
    return FitResult("per_level", [lv], metrics={"rmse_N": 4e3, "nrmse": 1.5, "r2": r2,
                                                 "n_params": 12, "bic": float("nan")},
                     validation={"rmse_N": 5e3, "nrmse": 2.0, "r2": r2})


def test_fit_with_r2_at_most_zero_warns_in_stderr_and_json(S, monkeypatch, capsys):
    import fits.estimation.fit

    folder, before = S
    monkeypatch.setattr(fits.estimation.fit, "fit", lambda *a, **k: _fake_fit(-6.6e32))
    assert main(["fit", str(folder), "--json"]) == 0
    out, err = capsys.readouterr()
    report = strict_json(out)                                     # bic NaN became null
    assert report["metrics"]["bic"] is None
    assert any("R² = -6.6e+32 ≤ 0" in w for w in report["metrics"]["warnings"])
    assert any("R²" in w for w in report["warnings"])
    warn = [ln for ln in err.splitlines() if "R²" in ln]
    assert warn and all(ln.startswith("workbench fit: warning: ") for ln in warn)
    assert main(["fit", str(folder)]) == 0
    assert "R² = -6.6e+32 ≤ 0" in capsys.readouterr().err
    monkeypatch.setattr(fits.estimation.fit, "fit", lambda *a, **k: _fake_fit(0.97))
    assert main(["fit", str(folder), "--json"]) == 0
    assert "R²" not in capsys.readouterr().err
    assert digest(folder) == before


def test_fit_with_non_finite_parameters_is_not_written(S, tmp_path, monkeypatch, capsys):
    import fits.estimation.fit

    folder, _ = S
    monkeypatch.setattr(fits.estimation.fit, "fit", lambda *a, **k: _fake_fit(0.9, c0=float("nan")))
    refused(capsys, ["fit", folder, "--out", tmp_path / "f.json"], "c0", "not written")
    assert not (tmp_path / "f.json").exists()


def test_evaluate_of_a_wrong_but_valid_fit_warns_r2(S, tmp_path, capsys):
    folder, before = S
    d = good_fit()
    for lv in d["levels"]:                      # a 50 kN offset force: far from the data
        lv["params"].update(k1=1e5, x0=0.5)
    assert main(["evaluate", str(folder), "--fit", str(write(tmp_path / "w.json", d)),
                 "--json"]) == 0
    out, err = capsys.readouterr()
    report = strict_json(out)
    assert report["r2"] <= 0 and report["metrics"]["warnings"]
    assert "workbench evaluate: warning: R²" in err
    assert digest(folder) == before


def test_simulate_json_is_strict_even_when_a_metric_is_not_finite(monkeypatch, capsys):
    import workbench.commands.simulate as sim

    real = sim._summary

    def with_nan(result):
        out = real(result)
        out["bodies"]["head"]["crest_factor"] = float("nan")    # as a diverged run would give
        return out
    monkeypatch.setattr(sim, "_summary", with_nan)
    assert main(["simulate", "--damper", "passive", "--duration", "0.3", "--json"]) == 0
    out, err = capsys.readouterr()
    data = strict_json(out)
    assert data["runs"][0]["bodies"]["head"]["crest_factor"] is None
    assert err.strip().startswith("workbench simulate: warning: ")       # one line says so
    assert "not finite, written as null: runs[0].bodies.head.crest_factor" in err
    assert len(err.strip().splitlines()) == 1

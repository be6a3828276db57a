"""analyze on a system file: values read from its components, with their sources; overrides; errors."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from wpl_mbd.analysis import delays as dl
from wpl_mbd.analysis.from_system_file import system_analysis_params
from wpl_mbd.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
SYSTEM = ROOT / "models" / "systems" / "paper-experiment.toml"


def _copy(tmp_path: Path, name: str, damping: float | None = None, extra: str = "") -> Path:
    text = SYSTEM.read_text().replace(
        'scenario = "../paper-experiment.toml"',
        f'scenario = "{(ROOT / "models" / "paper-experiment.toml").as_posix()}"',
    )
    if damping is not None:
        text = text.replace("damping_N_s_per_m = 20.0", f"damping_N_s_per_m = {damping}")
    path = tmp_path / name
    path.write_text(text + extra)
    return path


def _robot_force_dm(params) -> float:
    locs = dl.location_margins(
        params.mode, params.compliant, params.human(params.human_stiffness_N_per_m), params.sensor()
    )
    return locs["robot_impedance_force"]["margins"].delay_margin_s


@pytest.fixture(scope="module")
def paper():
    return system_analysis_params(SYSTEM)


def test_values_come_from_the_system_files_components(paper):
    p, src, extra = paper
    assert (p.human_mass_kg, p.human_damping_Ns_per_m, p.human_stiffness_N_per_m) == (1.5, 20.0, 200.0)
    assert (p.human_contact_stiffness_N_per_m, p.human_contact_damping_Ns_per_m) == (2000.0, 50.0)  # FMU starts
    assert src["human_damping_Ns_per_m"].endswith("components.human.parameters.damping_N_s_per_m")
    assert "FMU msd_human start value" in src["human_mass_kg"]
    assert (p.compliant.stiffness_N_per_m, p.compliant.damping_Ns_per_m, p.mode) == (500.0, 60.0, "compliant")
    assert (p.sensor_rate_Hz, p.sensor_delay_s, p.sensor_sigma_N) == (100.0, 0.01, 0.1)
    lo, hi = p.robot_mass_range_kg
    assert 0.3 < lo < 0.6 and 1.2 < hi < 2.0 and p.compliant.mass_kg == lo  # the DART Sawyer's Lambda
    assert p.K_h == pytest.approx(1.0 / (1 / 200.0 + 1 / 2000.0 + 1 / 500.0))  # arm, contact, K_p in series
    # the scenario's arm interval [100, 400] N/m through the same chain
    assert p.K_h_interval == pytest.approx((1 / (1 / 100 + 1 / 2000 + 1 / 500), 1 / (1 / 400 + 1 / 2000 + 1 / 500)))


def test_changing_the_fmu_damping_in_a_copy_changes_the_report(paper, tmp_path):
    p0, _, _ = paper
    path = _copy(tmp_path, "damped.toml", damping=40.0, extra="\n[analysis]\nsensor_sigma_N = 0.3\n")
    p1, src1, _ = system_analysis_params(path)
    assert p1.human_damping_Ns_per_m == 40.0 and p0.human_damping_Ns_per_m == 20.0
    assert p1.sensor_sigma_N == 0.3 and "override" in src1["sensor_sigma_N"]
    assert _robot_force_dm(p1) != pytest.approx(_robot_force_dm(p0), rel=1e-3)
    from wpl_mbd.analysis.report import analyze

    res = analyze(p1, tmp_path / "report")
    data = json.loads((tmp_path / "report" / "analysis.json").read_text())
    assert data["human"]["damping_Ns_per_m"] == 40.0
    assert (
        "damped.toml components.human.parameters.damping_N_s_per_m" in (tmp_path / "report" / "report.md").read_text()
    )
    for mode in ("compliant", "tracking"):
        m = data["margins"][mode]
        assert {"phase_margin_deg", "delay_margin_s", "L_inf", "crossovers", "delays"} <= set(m)
        for c in m["crossovers"]:
            assert {"frequency_rad_s", "direction", "phase_margin_deg", "delay_margin_s"} <= set(c)
        assert data["sampled_data"][mode]["spectral_radius_per_step"] < 1
    md = (tmp_path / "report" / "report.md").read_text()
    assert md.index("## Sampled-data model") < md.index("## Summary")  # the report leads with it
    dm = res["margins"]["compliant"]["delays"]["robot_impedance_force"]["delay_margin_s"]
    assert math.isfinite(dm) and dm == pytest.approx(_robot_force_dm(p1))


def test_unknown_analysis_key_is_rejected_before_any_component_is_built(tmp_path):
    path = _copy(tmp_path, "bad.toml", extra="\n[analysis]\nhuman_mass = 2.0\n")
    with pytest.raises(ConfigError, match=r"bad.toml.*analysis.human_mass.*unknown key"):
        system_analysis_params(path)
    path = _copy(tmp_path, "bad2.toml", extra="\n[analysis]\nrobot_mass_kg = -1.0\n")
    with pytest.raises(ConfigError, match=r"analysis.robot_mass_kg.*>= 0"):
        system_analysis_params(path)

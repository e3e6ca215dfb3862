"""Configuration loading: every kind of bad input names file, line, key and what is allowed."""

from __future__ import annotations

import ipaddress
import math
from pathlib import Path

import pytest

from airspring_rt.app.config_loader import load_config
from airspring_rt.config import StandConfig
from airspring_rt.errors import ConfigError
from tests.conftest import IN_M, LB_N, PSI_PA, ROOT

LANGLEY = (ROOT / "config" / "langley.yaml").read_text()


def _write(tmp_path: Path, text: str, name: str = "stand.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def _line_starting(prefix: str) -> int:
    return next(i for i, ln in enumerate(LANGLEY.splitlines(), 1) if ln.startswith(prefix))


def _replace(old: str, new: str) -> str:
    assert old in LANGLEY, old
    return LANGLEY.replace(old, new, 1)


def test_langley_values_in_si(langley: StandConfig) -> None:
    s = langley.spring
    assert math.isclose(s.effective_area_m2, 552 * IN_M**2)
    assert math.isclose(s.design_height_m, 7.25 * IN_M)
    assert math.isclose(s.volume_design_m3, 4350 * IN_M**3)
    assert math.isclose(s.volume_slope_m2, 600 * IN_M**2)  # A_W = V_H / H (PAPER_NOTES 1)
    assert math.isclose(langley.bleed.nozzle_coefficient_m2_s, 15e-5 * IN_M**2)
    assert math.isclose(langley.vehicle.weight_max_n, 100_000 * LB_N, rel_tol=1e-9)
    assert math.isclose(langley.vehicle.max_drain_rate_n_s, 670 * LB_N, rel_tol=1e-9)
    assert math.isclose(langley.limits.personnel_pressure_gauge_pa, 20 * PSI_PA, rel_tol=1e-9)
    assert langley.can.interface == "socketcan" and langley.can.channel == "can0"
    assert langley.sim is None
    assert langley.control.period_ns == 4_000_000


def test_sim_yaml_overlays_langley(sim_cfg: StandConfig, langley: StandConfig) -> None:
    assert sim_cfg.can.interface == "virtual"
    assert sim_cfg.sim is not None and sim_cfg.sim.start == "at_height"
    assert math.isclose(sim_cfg.sim.initial_weight_n, 41_500 * LB_N, rel_tol=1e-9)
    assert sim_cfg.spring == langley.spring


def test_unknown_key_names_file_line_and_allowed(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace("  gamma: 1.4", "  gama: 1.4\n  gamma: 1.4"))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    err = e.value
    assert err.key == "spring.gama" and err.problem == "unknown key"
    assert err.file == str(p) and err.line == _line_starting("  gamma: 1.4")
    assert "sidewall_damping" in str(err)  # the allowed keys are listed


def test_missing_key(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace('  design_height: "7.25 in"', ""))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.key == "spring.design_height" and e.value.problem == "missing key"
    assert str(p) in str(e.value)


def test_wrong_dimension(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace('design_height: "7.25 in"', 'design_height: "7.25 kg"'))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    msg = str(e.value)
    assert e.value.key == "spring.design_height" and "wrong dimension" in msg
    assert "'7.25 kg'" in msg and "1 in .. 40 in" in msg


def test_out_of_range(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace('design_height: "7.25 in"', 'design_height: "70 in"'))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.problem == "out of range" and "1 in .. 40 in" in str(e.value)


def test_bare_number_needs_unit(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace('design_height: "7.25 in"', "design_height: 7.25"))
    with pytest.raises(ConfigError, match="no unit"):
        load_config(p)


def test_absolute_pressure_in_gauge_key_refused(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace('personnel_pressure: "20 psig"', 'personnel_pressure: "20 psia"'))
    with pytest.raises(ConfigError, match="gauge"):
        load_config(p)


def test_bad_choice(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace("characteristic: linear", "characteristic: quick_opening"))
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert "linear | equal_percentage" in str(e.value)


def test_cross_check(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace('weight_min: "8000 lb"', 'weight_min: "200000 lb"'))
    with pytest.raises(ConfigError, match=r"below vehicle\.weight_max"):
        load_config(p)


def test_bad_yaml_has_a_line(tmp_path: Path) -> None:
    p = _write(tmp_path, "spring:\n  a: [1, 2\nair: {}\n")
    with pytest.raises(ConfigError) as e:
        load_config(p)
    assert e.value.line is not None and "not valid YAML" in str(e.value)


def test_missing_base_file(tmp_path: Path) -> None:
    p = _write(tmp_path, "base: nowhere.yaml\n")
    with pytest.raises(ConfigError, match="base file not found"):
        load_config(p)


def test_error_in_overlay_names_the_overlay_file(tmp_path: Path) -> None:
    _write(tmp_path, LANGLEY, "langley.yaml")
    top = _write(tmp_path, "base: langley.yaml\nspring:\n  gamma: 3.0\n", "top.yaml")
    with pytest.raises(ConfigError) as e:
        load_config(top)
    assert e.value.file == str(top) and e.value.line == 3 and e.value.key == "spring.gamma"


def test_overrides(tmp_path: Path) -> None:
    cfg = load_config(ROOT / "config" / "sim.yaml", {"bleed.nozzle_coefficient": "3.2e-4 in^2/s"})
    assert math.isclose(cfg.bleed.nozzle_coefficient_m2_s, 3.2e-4 * IN_M**2)
    with pytest.raises(ConfigError) as e:
        load_config(
            ROOT / "config" / "sim.yaml",
            {"bleed.nozzle_coefficent": "1 in^2/s"},
            overrides_file="scenario.yaml",
        )
    assert e.value.file == "scenario.yaml" and e.value.problem == "unknown key"


def test_mavlink_address_must_be_loopback(tmp_path: Path) -> None:
    p = _write(tmp_path, _replace('address: "127.0.0.1:14560"', 'address: "192.0.2.7:14560"'))
    with pytest.raises(ConfigError, match="loopback"):
        load_config(p)


def test_optional_string_may_be_null(tmp_path: Path) -> None:
    p = _write(
        tmp_path,
        _replace("signing_key: /etc/airspring-rt/mavlink.key", "signing_key: null"),
    )
    assert load_config(p).daemon.mavlink.signing_key is None


# -- the stand network (issue 11, E): 192.0.2.x is TEST-NET, a value only, never contacted ----


def _mav(tmp_path: Path, body: str) -> Path:
    return _write(
        tmp_path,
        f"base: {ROOT / 'config' / 'sim.yaml'}\ndaemon:\n  mavlink:\n{body}",
        name="net.yaml",
    )


#: The one IPv4 network of prefix length 0, spelled by the library rather than in the source.
EVERY_IPV4 = str(ipaddress.IPv4Network((0, 0)))


@pytest.mark.parametrize(
    ("body", "key", "says"),
    [
        ('    address: "192.0.2.10:14560"\n', "daemon.mavlink.address", "signing_key"),
        (
            '    address: "192.0.2.10:14560"\n    signing_key: /k\n',
            "daemon.mavlink.allow",
            "allow-list",
        ),
        (
            # a /0 allow-list (built, never bound or contacted) is refused
            f'    address: "192.0.2.10:14560"\n    signing_key: /k\n    allow: "{EVERY_IPV4}"\n',
            "daemon.mavlink.allow",
            "every address",
        ),
        (
            '    address: "127.0.0.1:14560"\n    allow: "10.1.2.3/8"\n',
            "daemon.mavlink.allow",
            "CIDR",
        ),
        ('    address: "stand.example:14560"\n', "daemon.mavlink.address", "IP address"),
        ('    address: "14560"\n', "daemon.mavlink.address", "host:port"),
    ],
)
def test_a_stand_network_address_needs_signing_and_an_allow_list(
    tmp_path: Path, body: str, key: str, says: str
) -> None:
    with pytest.raises(ConfigError, match=key) as exc:
        load_config(_mav(tmp_path, body))
    assert says in str(exc.value)


def test_a_stand_network_address_with_signing_and_allow_list_loads(tmp_path: Path) -> None:
    cfg = load_config(
        _mav(
            tmp_path,
            '    address: "192.0.2.10:14560"\n    signing_key: /k\n'
            '    allow: "192.0.2.0/28, 2001:db8::/64"\n',
        )
    )
    assert cfg.daemon.mavlink.allow == "192.0.2.0/28, 2001:db8::/64"
    assert load_config(_mav(tmp_path, '    address: "[::1]:14560"\n')).daemon.mavlink.allow == ""

"""Config: the dump loads back unchanged; every error names its key."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from common.config import Config, ConfigError, from_dict, from_toml, to_toml
from common.runtime.configfile import load

ROOT = Path(__file__).resolve().parents[1]


def test_dump_loads_back_unchanged() -> None:
    text = to_toml(Config())
    assert from_toml(text) == Config()
    assert to_toml(from_toml(text)) == text


def test_cli_dump_loads_back_unchanged(tmp_path: Path) -> None:
    out = subprocess.run([sys.executable, "-m", "teleop", "config", "--dump"], cwd=ROOT, capture_output=True,
                         text=True, check=True)  # fmt: skip
    f = tmp_path / "c.toml"
    f.write_text(out.stdout)
    assert load(f) == Config()


def test_partial_file_takes_defaults_and_changes_only_what_it_says() -> None:
    c = from_toml("[anfis]\ngamma = 50\n[slave.disturbance]\nconstant = [2.0, 0]\n")
    assert c.anfis.gamma == 50.0 and isinstance(c.anfis.gamma, float)
    assert c.slave.disturbance.constant == (2.0, 0.0)
    assert c.slave.arm == Config().slave.arm
    assert c.rbf == Config().rbf


@pytest.mark.parametrize(
    "data,key",
    [
        ({"sim": {"dt": 0}}, "sim.dt"),
        ({"sim": {"dtt": 0.001}}, "sim.dtt: unknown key"),
        ({"bogus": {}}, "bogus: unknown key"),
        ({"master": {"arm": {"m1": -1.0}}}, "master.arm.m1"),
        ({"slave": {"q0": [1.0]}}, "slave.q0: expected 2 values"),
        ({"slave": {"q0": [1.0, "a"]}}, r"slave.q0\[1\]: expected a number"),
        ({"impedance": {"K": [100.0, 0.0]}}, "impedance.K"),
        ({"anfis": {"max_rules": 2.5}}, "anfis.max_rules: expected an integer"),
        ({"anfis": {"centres": "kmeans"}}, "anfis.centres"),
        ({"slave": {"water": {"enabled": "yes"}}}, "slave.water.enabled: expected true or false"),
        ({"slave": {"water": {"buoyancy": 1.0}}}, "slave.water.buoyancy"),
        ({"dob": {"method": "magic"}}, "dob.method"),
        ({"sim": "fast"}, "sim: expected a table"),
        ({"path": {"radius": float("nan")}}, "path.radius: must be finite"),
    ],
)
def test_errors_name_the_key(data: dict, key: str) -> None:
    with pytest.raises(ConfigError, match=key):
        from_dict(data)


def test_invalid_toml_and_missing_file_are_clear(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not valid TOML"):
        from_toml("[sim\n")
    with pytest.raises(ConfigError, match="cannot read config"):
        load(tmp_path / "missing.toml")


def test_cli_reports_config_errors_before_running(tmp_path: Path) -> None:
    f = tmp_path / "bad.toml"
    f.write_text("[pid]\nkp = [1.0, -2.0]\n")
    r = subprocess.run([sys.executable, "-m", "teleop", "sim", "--config", str(f), "--out", str(tmp_path / "o")],
                       cwd=ROOT, capture_output=True, text=True)  # fmt: skip
    assert r.returncode == 2
    assert "pid.kp" in r.stderr
    assert not (tmp_path / "o").exists()

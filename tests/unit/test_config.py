"""Config loading (epsrig/config.py): every validation error is one line naming file, key and what
was expected; `--set` overrides go through the same validation."""

from __future__ import annotations

import math

import pytest

from epsrig.cli import exit_code
from epsrig.config import (
    Q,
    Section,
    apply_overrides,
    config_path,
    load_toml,
    parse_override,
    parse_quantity,
    resolve,
    unit_of_field,
)
from epsrig.errors import EpsrigError


class Limits(Section):
    x_r_soft: Q("m", gt=0, le=0.075) = 0.07
    omega_max: Q("rad/s", gt=0) = 10.0


class Rig(Section):
    name: str
    node_id: int = 5
    limits: Limits = Limits()


def _load(tmp_path, text, overrides=None, model=Rig):
    p = tmp_path / "rig.toml"
    p.write_text(text)
    return p, (lambda: load_toml(p, model, overrides))


def _error(fn) -> str:
    with pytest.raises(EpsrigError) as ei:
        fn()
    msg = str(ei.value)
    assert "\n" not in msg and exit_code(ei.value) == 2
    return msg


def test_valid_file_with_units_is_converted_to_si(tmp_path):
    _, load = _load(tmp_path, 'name = "lab"\n[limits]\nx_r_soft = "60 mm"\nomega_max = "120 deg/s"\n')
    cfg = load()
    assert cfg.name == "lab" and cfg.node_id == 5
    assert cfg.limits.x_r_soft == pytest.approx(0.06)
    assert cfg.limits.omega_max == pytest.approx(120 * math.pi / 180)
    assert unit_of_field(Limits, "x_r_soft") == "m" and unit_of_field(Rig, "name") == ""


def test_unknown_key(tmp_path):
    p, load = _load(tmp_path, 'name = "lab"\n[limits]\nx_r_sfot = 0.05\n')
    assert _error(load) == f"{p}: unknown key 'limits.x_r_sfot'"
    p, load = _load(tmp_path, 'name = "lab"\n[limitz]\n')
    assert _error(load) == f"{p}: unknown key 'limitz'"


def test_wrong_type(tmp_path):
    p, load = _load(tmp_path, 'name = "lab"\nnode_id = "five"\n')
    msg = _error(load)
    assert msg.startswith(f"{p}: key 'node_id': ") and "integer" in msg and "'five'" in msg
    p, load = _load(tmp_path, 'name = "lab"\n[limits]\nomega_max = true\n')
    assert "key 'limits.omega_max': expected a number in rad/s, got a boolean" in _error(load)
    p, load = _load(tmp_path, 'name = "lab"\n[limits]\nomega_max = "fast"\n')
    assert "key 'limits.omega_max': expected a number in rad/s" in _error(load)


def test_missing_required_value(tmp_path):
    p, load = _load(tmp_path, "node_id = 3\n")
    assert _error(load) == f"{p}: missing required key 'name'"


def test_out_of_range(tmp_path):
    p, load = _load(tmp_path, 'name = "lab"\n[limits]\nx_r_soft = 0.2\n')
    msg = _error(load)
    assert msg.startswith(f"{p}: key 'limits.x_r_soft': ") and "0.075" in msg and "0.2" in msg
    p, load = _load(tmp_path, 'name = "lab"\n[limits]\nx_r_soft = "-5 mm"\n')
    assert "greater than 0" in _error(load)


def test_wrong_unit(tmp_path):
    p, load = _load(tmp_path, 'name = "lab"\n[limits]\nx_r_soft = "70 Nm"\n')
    msg = _error(load)
    assert msg.startswith(f"{p}: key 'limits.x_r_soft': unit 'Nm' is not a unit of m (accepted: m, mm")
    p, load = _load(tmp_path, 'name = "lab"\n[limits]\nomega_max = "3 furlongs"\n')
    assert "unit 'furlongs' is not a unit of rad/s" in _error(load)


def test_not_toml_and_missing_file(tmp_path):
    p, load = _load(tmp_path, "name = \n")
    assert _error(load).startswith(f"{p}: not valid TOML")
    assert _error(lambda: load_toml(tmp_path / "nope.toml", Rig)) == f"{tmp_path / 'nope.toml'}: file not found"


def test_set_overrides_are_validated_like_the_file(tmp_path):
    p, load = _load(tmp_path, 'name = "lab"\n', ["limits.x_r_soft=50 mm", "node_id=7", "name=rig2"])
    cfg = load()
    assert cfg.limits.x_r_soft == pytest.approx(0.05) and cfg.node_id == 7 and cfg.name == "rig2"
    # what the user typed is blamed on --set KEY, not on the file it was applied to; the value once
    for ov, expect in [(["limits.x_r_soft=80 mm"], "--set limits.x_r_soft: "),
                       (["limits.bogus=1"], f"--set limits.bogus: unknown key (not a key of {p})"),
                       (["node_id=abc"], "--set node_id: "),
                       (["limits.x_r_soft=3 s"], "--set limits.x_r_soft: unit 's' is not a unit of m")]:
        _, load = _load(tmp_path, 'name = "lab"\n', ov)
        msg = _error(load)
        assert msg.startswith(expect) and msg.count(repr(ov[0].split("=", 1)[1])) <= 1, msg
    _, load = _load(tmp_path, 'name = "lab"\nnode_id = "x"\n', ["limits.x_r_soft=50 mm"])
    assert _error(load).startswith(f"{p} (with --set): key 'node_id'"), "the file's own error names the file"
    assert _error(lambda: parse_override("node_id")) == "--set 'node_id': expected key=value"
    assert "empty key" in _error(lambda: parse_override("a..b=1"))
    assert "'name' is a value, not a section" in _error(lambda: apply_overrides({"name": "x"}, ["name.sub=1"]))
    data = {"limits": {"x_r_soft": 0.07}}
    out = apply_overrides(data, ["limits.x_r_soft=0.05"])
    assert data == {"limits": {"x_r_soft": 0.07}} and out == {"limits": {"x_r_soft": 0.05}}  # no mutation
    assert parse_override("a.b=[1, 2]") == (["a", "b"], [1, 2])
    assert parse_override("mode=velocity") == (["mode"], "velocity")


def test_parse_quantity():
    assert parse_quantity("1e-3 m", "m") == 1e-3
    assert parse_quantity(" -5 mm ", "m") == pytest.approx(-5e-3)
    assert parse_quantity("60 rpm", "rad/s") == pytest.approx(2 * math.pi)
    assert parse_quantity(3, "N") == 3.0 and isinstance(parse_quantity(3, "N"), float)
    assert parse_quantity("2.5", "N") == 2.5  # no unit: SI
    with pytest.raises(ValueError, match="not a unit of N"):
        parse_quantity("2 Nm", "N")
    with pytest.raises(KeyError):
        Q("parsec")


def test_reference_eps_params_file_and_its_errors(tmp_path):
    from estimator.params import load_params

    ref = config_path("eps.toml")
    p = load_params(ref)
    assert p.mechanics.i_APA == 2400.0 and p.friction.k0_neg == 0.1258 and p.lugre.sigma0 == 4.5
    p = load_params(ref, ["friction.k0_pos=0.06 Nm", "mechanics.x_r_max=70 mm"])
    assert p.friction.k0_pos == 0.06 and p.mechanics.x_r_max == pytest.approx(0.07)
    with pytest.raises(EpsrigError, match=r"^--set params\.mechanics\.J_1m: "):
        load_params(ref, ["mechanics.J_1m=-1"], set_prefix="params.")
    bad = tmp_path / "eps.toml"
    bad.write_text(ref.read_text().replace("k0_pos = 0.056", "k0_pos = 0.056\nk0_zero = 1"))
    assert _error(lambda: load_params(bad)) == f"{bad}: unknown key 'friction.k0_zero'"


def test_resolve_names_and_paths(tmp_path, monkeypatch):
    assert resolve("eps") == config_path("eps.toml")
    f = tmp_path / "mine.toml"
    f.write_text("")
    assert resolve(f) == f
    monkeypatch.setenv("EPSRIG_CONFIG_DIR", str(tmp_path))
    assert resolve("mine") == f
    assert "no such file" in _error(lambda: resolve("nothing_here"))


def test_resolve_never_swaps_a_mistyped_path_for_a_config_file(tmp_path):
    """`--params somewhere/eps.toml` that does not exist must not quietly load config/eps.toml."""
    missing = tmp_path / "eps.toml"
    assert _error(lambda: resolve(missing)) == f"{missing}: file not found"
    assert "is a folder" in _error(lambda: resolve(tmp_path))


def test_params_names_resolve_the_same_for_every_loader():
    """`--params eps` means config/eps.toml for estimate, compare, diagnose, fit and run alike: they
    all go through estimator.params.load_params -> epsrig.config.resolve."""
    from epsrig.app import load_params_file
    from estimator.params import load_params
    from procedures.session import prepare

    by_name, by_path = load_params("eps"), load_params(config_path("eps.toml"))
    assert by_name == by_path
    assert load_params_file("eps").params == by_path
    assert prepare("step", params_path="eps").params_path == config_path("eps.toml")


def test_lab_rig_config_loads_and_validates():
    """The shipped example of the real rig is a valid lab config: two buses, the ECU, both CANopen
    drives and the load cell, with limits inside the safety model's bounds."""
    from procedures.session import load_rig
    from rig.config import RigConfig

    cfg = load_rig("lab")
    assert type(cfg) is RigConfig and cfg.kind == "lab" and cfg.name == "rig.lab"
    assert set(cfg.buses) == {"ecu", "drives"}
    assert cfg.ecu.bus == "ecu" and cfg.linear_motor.bus == "drives" == cfg.steering_robot.bus
    assert cfg.linear_motor.node_id != cfg.steering_robot.node_id
    assert cfg.limits.omega_sw_max < cfg.limits.omega_sw_trip
    assert cfg.loadcell.port == "/dev/ttyUSB0" and cfg.fs == 1000.0

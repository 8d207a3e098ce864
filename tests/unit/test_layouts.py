"""The positional layouts are derived from one ordered tuple of names each, and a value keeps its name
from end to end: the plant kernels' parameter, state and truth vectors, the `Reading` the rig builds
from its clients and the /signals rows of the log that come from it."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from epsrig.log import LogReader, LogWriter
from epsrig.signals import CONTRACT_NAMES, SIGNAL_COLUMNS, signal_row
from rig.backends import load_rig
from rig.clock import VirtualClock
from rig.command import Reading
from rig.control import RigControl
from rig.sim.config import SimConfig, load_sim_config
from rig.sim.plant import Plant, _truth
from rig.sim.plant_layout import (
    PARAM_NAMES,
    STATE_NAMES,
    TRUTH_NAMES,
    Param,
    State,
    Truth,
    initial_state,
    plant_params,
)

READING_FIELDS = tuple(f.name for f in dataclasses.fields(Reading))


@pytest.mark.parametrize("names, layout", [(PARAM_NAMES, Param), (STATE_NAMES, State), (TRUTH_NAMES, Truth)])
def test_each_plant_layout_is_its_names_in_order(names, layout):
    assert len(set(names)) == len(names)
    assert [m.name for m in layout] == list(names)
    assert [int(m) for m in layout] == list(range(len(names)))


@pytest.mark.parametrize("names", [SIGNAL_COLUMNS, READING_FIELDS])
def test_the_signal_layouts_have_unique_names(names):
    assert len(set(names)) == len(names)


# a [sim] key set to a value of its own -> the one parameter it sets
CONFIG_PARAMS = [("plant.J_sw=0.05", "J_sw"), ("plant.c_sen=120", "c_sen"), ("friction.k0_pos=0.06", "k0_pos"),
                 ("friction.kr_neg=5e-5", "kr_neg"), ("robot.Kp=7", "Kp"), ("temperature.R_th=0.6", "R_th"),
                 ("linear_motor.F_max=7000", "F_max"), ("effects.backlash.lash=0.0005", "backlash_lash"),
                 ("mismatch.quadrant_friction.q3=1.5", "q3")]


@pytest.mark.parametrize("override, name", CONFIG_PARAMS)
def test_a_config_value_lands_in_its_own_parameter(override, name):
    p0, p1 = plant_params(load_sim_config()), plant_params(load_sim_config(overrides=[override]))
    assert [PARAM_NAMES[i] for i in np.flatnonzero(p0 != p1)] == [name]
    assert p1[Param[name]] == float(override.partition("=")[2])


# true value -> the plant state it is read from (the same quantity, no arithmetic between them)
TRUTH_OF_STATE = {"omega_rot": "omega_rot", "phi_rot": "phi_rot", "F_r": "F_lc", "x_r": "x_r", "delta_sw": "phi_sw",
                  "omega_sw": "omega_sw", "temp": "temp", "T_f": "T_f", "end_stop": "end_stop", "z": "z",
                  "x_t": "x_t", "F_tie": "F_ti", "T_robot": "T_robot", "T_rip": "T_rip", "omega_ba": "omega_ba",
                  "t": "time", "T_em_ecu": "T_em"}


def test_the_truth_kernel_reads_each_state_by_its_name():
    cfg = SimConfig()
    s = initial_state(cfg)
    s[:] = 1.0 + np.arange(len(STATE_NAMES))  # every state a value of its own
    out = np.zeros(len(TRUTH_NAMES))
    _truth(s, plant_params(cfg), out)
    for truth, state in TRUTH_OF_STATE.items():
        assert out[Truth[truth]] == s[State[state]], truth


def test_plant_truth_and_measure_are_keyed_by_the_layouts():
    plant = Plant(SimConfig(), seed=0)
    plant.step(1e-3, 0.2, 100.0, 1, 0.5)
    truth = plant.truth
    assert tuple(truth) == TRUTH_NAMES
    assert truth["omega_rot"] == plant._s[State.omega_rot] and truth["t"] == plant._s[State.time]


class _Ecu:
    T_sen, T_em, omega_rot, phi_rot, temp = 1.0, 2.0, 3.0, 4.0, 5.0
    t_status, override_state, fault_bits = -0.5, 1, 6
    t_sensors = -0.25

    def set_override(self, enable, T): ...

    def transmit(self, t): ...


class _Drive:
    def __init__(self, cfg, position, velocity, torque, state):
        self.cfg, self.position, self.velocity, self.torque = cfg, position, velocity, torque
        self.state, self.interlock, self.t_update, self.t_heartbeat = state, False, -0.125, -1.0


class _Loadcell:
    F_r, t_update = 7.0, -0.0625


def test_each_client_value_reaches_its_reading_field_and_signals_column(tmp_path):
    cfg = load_rig("sim")
    ecu, lc = _Ecu(), _Loadcell()
    lm = _Drive(cfg.linear_motor, 8.0, 9.0, 10.0, "OPERATION ENABLED")
    robot = _Drive(cfg.steering_robot, 11.0, 12.0, 13.0, "SWITCHED ON")
    rd = RigControl(cfg, VirtualClock(cfg.fs), ecu, lm, robot, lc, [], {}).read()
    expect = {"T_sen": ecu.T_sen, "T_em": ecu.T_em, "omega_rot": ecu.omega_rot, "phi_rot": ecu.phi_rot,
              "temp": ecu.temp, "F_r": lc.F_r, "x_r": lm.position, "delta_sw": robot.position,
              "omega_sw": robot.velocity, "F_lm_actual": lm.torque, "override_state": 1, "ecu_fault_bits": 6}
    assert {k: getattr(rd, k) for k in expect} == expect
    assert rd.age == {"ecu": 0.25, "loadcell": 0.0625, "linear_motor": 0.125, "steering_robot": 0.125,
                      "ecu_status": 0.5}
    assert rd.drive_state == {"linear_motor": lm.state, "steering_robot": robot.state}
    # the /signals columns are the Reading's decoded contract signals
    assert set(SIGNAL_COLUMNS) == {n for n in READING_FIELDS if n in CONTRACT_NAMES} - {"t"}
    path = tmp_path / "row.mcap"
    with LogWriter(path, metadata={"procedure": "layout"}) as w:
        w.add_signals("/signals", list(SIGNAL_COLUMNS))
        w.write("/signals", 0.001, signal_row(rd))
    got = LogReader(path).signals(list(SIGNAL_COLUMNS))
    for name in SIGNAL_COLUMNS:
        assert got[name].tolist() == [expect[name]], name
    assert math.isclose(float(got["t"][0]), 0.001)

"""Sensor path of the simulated rig: what the ECU, the load-cell amplifier, the linear-motor encoder
and the steering-robot encoder report, from the plant's true values.

Per 1 kHz tick and channel (config `[sim.sensors]`):
    ECU signals (T_sen, T_em, omega_rot, phi_rot, temp):
        v = truth delayed by the ECU filter delay (+ `signal_delay` on one signal), linear
            interpolation between ticks for fractional delays (a delay line, not a filter);
        T_sen also carries the torsion-bar sensor offset (`torque_offset` effect) before the delay;
        v += noise * N(0, 1);  v = lsb * round(v / lsb)
        phi_rot: resolver LSB = 2 pi / (pole_pairs * 2^resolver_bits), noise before quantisation.
    Load cell F_r, rack position x_r, steering-robot delta_sw / omega_sw: noise + quantisation,
        no ECU delay (their own devices; delta_sw LSB = 2 pi / 2^encoder_bits_sw). The rack position
        sensor is the linear-motor encoder at the tie-rod end (plant truth `x_t`), so tie-rod
        compliance and the `backlash` lash lie between measured x_r and phi_rot / i_APA.

Mismatch variants (`[sim.mismatch]`, off by default):
    ecu_lowpass: the ECU signals pass a 2nd-order low-pass (rig/sim/mismatch.py) instead of the
        `ecu_filter_delay` line (the `signal_delay` effect still delays its signal);
    resolver_speed: the ECU's omega_rot is a first-order low-pass of (phi[n] - phi[n-1]) / dt, phi the
        resolver angle (true angle + noise_phi_rot, quantised to the resolver LSB), instead of the
        true speed + white noise; it then passes the ECU delay (or low-pass) like the other signals.

Off-form truth `torque_lowpass` (`[sim.offform]`, off by default): T_sen and T_em pass a first-order
    low-pass (rig/sim/offform.py), the sensors' own bandwidth, before the ECU delay (or low-pass).

Noise is drawn from `numpy.random.Generator(PCG64(seed))` in blocks of `NOISE_BLOCK` ticks, so
the same seed and inputs give bit-identical values whether the plant is stepped online or run offline
(`rig.sim.plant.simulate`), and a different seed changes only the noise.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from rig.sim.mismatch import lowpass2_coeffs, lowpass2_hold, lowpass2_step
from rig.sim.offform import lowpass1_coeffs, lowpass1_step

MEAS_NAMES: tuple[str, ...] = ("T_sen", "T_em", "omega_rot", "phi_rot", "temp", "F_r", "x_r", "delta_sw",
                               "omega_sw")
N_MEAS = len(MEAS_NAMES)
N_ECU = 5  # the first five channels come from the ECU and pass its delay line
HIST = 64  # ticks of ECU history kept (max delay 60 ticks)
NOISE_BLOCK = 1024

HMASK = HIST - 1  # HIST is a power of two
# sensor parameter vector layout: noise[0:9], lsb[9:18], 1/lsb (0 = none) [18:27],
# delay_ticks[27:32], T_sen offset [32], then the mismatch variants' switches and coefficients
SP_NOISE = 0
SP_LSB = N_MEAS
SP_INV_LSB = 2 * N_MEAS
SP_DELAY = 3 * N_MEAS
SP_OFFSET = 3 * N_MEAS + N_ECU
(SP_LP_ON, SP_LP_B0, SP_LP_B1, SP_LP_B2, SP_LP_A1, SP_LP_A2, SP_RES_ON, SP_RES_A, SP_RES_INV_DT,
 SP_TLP_ON, SP_TLP_B0, SP_TLP_B1, SP_TLP_P, N_SP) = range(SP_OFFSET + 1, SP_OFFSET + 15)
K_OMEGA_ROT = MEAS_NAMES.index("omega_rot")
K_PHI_ROT = MEAS_NAMES.index("phi_rot")
# sensor filter state: previous resolver angle, speed low-pass output, two biquad states per ECU signal,
# output and previous input of the off-form torque low-pass for T_sen and T_em
SS_PHI_PREV = 0
SS_OMEGA_LP = 1
SS_LP = 2
SS_TLP = SS_LP + 2 * N_ECU
N_SS = SS_TLP + 4


def sensor_params(cfg, dt: float) -> np.ndarray:
    """Pack `SimConfig` sensor settings (and the sensor-path effects) into the kernel vector."""
    s, e = cfg.sensors, cfg.effects
    sp = np.zeros(N_SP)
    sp[SP_NOISE:SP_NOISE + N_MEAS] = [s.noise_T_sen, s.noise_T_em, s.noise_omega_rot, s.noise_phi_rot,
                                      s.noise_temp, s.noise_F_r, s.noise_x_r, 0.0, s.noise_omega_sw]
    lsb_phi = 2 * math.pi / (s.pole_pairs * 2.0**s.resolver_bits)
    lsb_sw = 2 * math.pi / 2.0**s.encoder_bits_sw
    lsb = np.array([s.lsb_T_sen, s.lsb_T_em, s.lsb_omega_rot, lsb_phi, s.lsb_temp, s.lsb_F_r, s.lsb_x_r,
                    lsb_sw, 0.0])
    sp[SP_LSB:SP_LSB + N_MEAS] = lsb
    sp[SP_INV_LSB:SP_INV_LSB + N_MEAS] = np.divide(1.0, lsb, out=np.zeros(N_MEAS), where=lsb > 0)
    m = cfg.mismatch
    delays = np.full(N_ECU, 0.0 if m.ecu_lowpass.enabled else s.ecu_filter_delay)
    if e.signal_delay.enabled:
        delays[MEAS_NAMES.index(e.signal_delay.signal)] += e.signal_delay.delay
    ticks = delays / dt
    if ticks.max() > HIST - 2:
        from epsrig.errors import EpsrigError

        raise EpsrigError(f"sim.sensors: ECU delay {delays.max() * 1e3:.1f} ms exceeds {HIST - 2} ticks")
    sp[SP_DELAY:SP_DELAY + N_ECU] = ticks
    sp[SP_OFFSET] = e.torque_offset.offset if e.torque_offset.enabled else 0.0
    if m.ecu_lowpass.enabled:
        sp[SP_LP_ON] = 1.0
        sp[SP_LP_B0:SP_LP_A2 + 1] = lowpass2_coeffs(m.ecu_lowpass.cutoff, m.ecu_lowpass.zeta, dt)
    if m.resolver_speed.enabled:
        sp[SP_RES_ON] = 1.0
        sp[SP_RES_A] = -math.expm1(-2 * math.pi * m.resolver_speed.cutoff * dt)
        sp[SP_RES_INV_DT] = 1.0 / dt
        sp[SP_NOISE + K_OMEGA_ROT] = 0.0
    if cfg.offform.torque_lowpass.enabled:
        sp[SP_TLP_ON] = 1.0
        sp[SP_TLP_B0:SP_TLP_P + 1] = lowpass1_coeffs(cfg.offform.torque_lowpass.tau, dt)
    return sp


class NoiseSource:
    """Seeded standard-normal noise, one row of N_MEAS values per tick, drawn in fixed blocks."""

    def __init__(self, seed: int):
        self.rng = np.random.Generator(np.random.PCG64(int(seed)))
        self.block = self._draw()
        self.i = 0

    def _draw(self) -> np.ndarray:
        # float32 normals: half the cost of float64 ones, and ample resolution for sensor noise
        return self.rng.standard_normal((NOISE_BLOCK, N_MEAS), dtype=np.float32)

    def row(self) -> np.ndarray:
        if self.i == NOISE_BLOCK:
            self.block = self._draw()
            self.i = 0
        r = self.block[self.i]
        self.i += 1
        return r

    def rows(self, n: int) -> np.ndarray:
        """n rows, the same sequence `row()` would give n times."""
        out = np.empty((n, N_MEAS), dtype=np.float32)
        k = 0
        while k < n:
            if self.i == NOISE_BLOCK:
                self.block = self._draw()
                self.i = 0
            m = min(n - k, NOISE_BLOCK - self.i)
            out[k:k + m] = self.block[self.i:self.i + m]
            self.i += m
            k += m
        return out


@njit(cache=True, inline="always")
def _quant(v, lsb, inv_lsb):
    if inv_lsb > 0.0:
        return lsb * math.floor(v * inv_lsb + 0.5)
    return v


@njit(cache=True, inline="always")
def _resolver_speed(phi_true, n, ss, sp, z):
    """The ECU's speed from its resolver angle: angle + noise_phi_rot * z, quantised to the resolver
    LSB, backward difference over one tick, first-order low-pass (state in ss)."""
    k = K_PHI_ROT
    phi = _quant(phi_true + sp[SP_NOISE + k] * z, sp[SP_LSB + k], sp[SP_INV_LSB + k])
    if n == 0:
        ss[SS_PHI_PREV] = phi
        ss[SS_OMEGA_LP] = 0.0
    d = (phi - ss[SS_PHI_PREV]) * sp[SP_RES_INV_DT]
    ss[SS_PHI_PREV] = phi
    ss[SS_OMEGA_LP] += sp[SP_RES_A] * (d - ss[SS_OMEGA_LP])
    return ss[SS_OMEGA_LP]


@njit(cache=True, inline="always")
def sense_tick(raw, n, hist, ss, sp, noise, out):
    """One sensor tick. raw: the N_MEAS undelayed true values of MEAS_NAMES at tick n (0, 1, ...);
    hist: (HIST, N_ECU) ring buffer; ss: (N_SS,) filter states; noise: N_MEAS standard normals;
    out: measured values."""
    w = n & HMASK
    for k in range(N_ECU):
        hist[w, k] = raw[k]
    if sp[SP_TLP_ON] != 0.0:  # the torque sensors' own bandwidth, before the ECU's filter
        for k in range(2):  # T_sen, T_em
            j = SS_TLP + 2 * k
            if n == 0:  # steady state for the first value
                ss[j] = ss[j + 1] = raw[k]
            hist[w, k] = lowpass1_step(raw[k], ss, j, sp[SP_TLP_B0], sp[SP_TLP_B1], sp[SP_TLP_P])
    hist[w, 0] += sp[SP_OFFSET]
    if sp[SP_RES_ON] != 0.0:
        hist[w, K_OMEGA_ROT] = _resolver_speed(raw[K_PHI_ROT], n, ss, sp, noise[K_OMEGA_ROT])
    lp_on = sp[SP_LP_ON] != 0.0
    for k in range(N_MEAS):
        if k < N_ECU:
            d = sp[SP_DELAY + k]
            i0 = int(d)
            fr = d - i0
            ia = n - i0
            if ia < 1:  # before the history starts: the first sample
                v = hist[0, k]
            else:
                v = (1.0 - fr) * hist[ia & HMASK, k] + fr * hist[(ia - 1) & HMASK, k]
            if lp_on:
                j = SS_LP + 2 * k
                if n == 0:
                    lowpass2_hold(v, ss, j, sp[SP_LP_B0], sp[SP_LP_B1], sp[SP_LP_B2], sp[SP_LP_A1], sp[SP_LP_A2])
                v = lowpass2_step(v, ss, j, sp[SP_LP_B0], sp[SP_LP_B1], sp[SP_LP_B2], sp[SP_LP_A1], sp[SP_LP_A2])
        else:
            v = raw[k]
        v += sp[SP_NOISE + k] * noise[k]
        out[k] = _quant(v, sp[SP_LSB + k], sp[SP_INV_LSB + k])


@njit(cache=True)
def _sense_run(raw, hist, ss, sp, noise, out):
    for n in range(raw.shape[0]):
        sense_tick(raw[n], n, hist, ss, sp, noise[n], out[n])


def sensor_run(cfg, raw: np.ndarray, seed: int = 0, dt: float = 1e-3) -> np.ndarray:
    """The sensor path alone over given true values: raw (n, N_MEAS) in MEAS_NAMES order, one row per
    tick of dt; returns the measured rows (same seeded noise as a plant run with this seed)."""
    raw = np.ascontiguousarray(raw, dtype=np.float64)
    out = np.empty_like(raw)
    _sense_run(raw, np.zeros((HIST, N_ECU)), np.zeros(N_SS), sensor_params(cfg, dt),
               NoiseSource(seed).rows(raw.shape[0]), out)
    return out

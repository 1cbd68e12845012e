"""Round cuts, the run-to-failure experiment, TDMS files and the manifest."""

from __future__ import annotations

import csv
import functools
import logging
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
from scipy import signal

from toolwatch._errors import ToolwatchError
from toolwatch.simulate._bearing import spindle_rise
from toolwatch.simulate._config import (
    G0,
    LAYERS_PER_TOOL,
    ROUNDS_PER_LAYER,
    SIMULATOR_VERSION,
    MillingConfig,
)
from toolwatch.simulate._forces import edge_loads, process_damping, static_forces
from toolwatch.simulate._kernel import background_forces, integrate_cut, sensor_output
from toolwatch.simulate._sensors import decimate, quantise, sensor_sos
from toolwatch.simulate._structure import Structure, build_structure
from toolwatch.simulate._wear import BREAK_IN_END_ROUNDS, break_in_stage, wear_curve

logger = logging.getLogger(__name__)

MANIFEST_COLUMNS = ("file", "tool", "layer", "round", "wear_um")
FORMAT = "toolwatch.simulate/1"
COOLANT_LIMITS_PCT = (4.0, 8.0)  # a shop keeps the emulsion within these [11]


class _Mapper(Protocol):
    def map(self, fn: Callable[[Any], Any], items: Iterable[Any], *,
            chunksize: int | None = None,
            progress: Callable[[int], None] | None = None) -> Iterator[Any]: ...


@dataclass(frozen=True)
class RoundConditions:
    """What differs from one round cut to the next (nuisances and wear).

    Attributes
    ----------
    workpiece : int
        Workpiece number (0-based); four layers per workpiece, a tool cuts 1.5 of them.
    material_factor : float
        Flow-stress factor of the workpiece material at this round (scales all
        force coefficients and wear-land stresses).
    coolant_pct : float
        Emulsion concentration during the round.
    force_factor : float
        Overall factor on the force coefficients (material and coolant).
    vb_um : ndarray (snapshots,)
        Flank wear during each snapshot.
    vb_end_um : float
        Wear measured after the round (the microscope value of [P]).
    runout_um : ndarray (flutes,)
        Radial runout of each tooth of this tool.
    sensitivity_mv_g : tuple of float
        Calibrated sensitivities (spindle, base) of the sensors used (what the DAQ
        stores; the true ones drift, ``sensor_gain``).
    break_in : ndarray of bool (snapshots,)
        Snapshot taken while the wear is in its break-in stage (the first
        ``BREAK_IN_END_ROUNDS`` round cuts of the curve; never with a constant wear).
    spindle_rise_k : ndarray (snapshots,)
        Spindle bearing temperature rise at each snapshot (warm-up over the shift).
    rise_k : float
        The rise the round's structure uses (its mid-round value).
    sensor_gain : ndarray (snapshots, 2)
        True / calibrated sensitivity of the spindle and base sensors at each snapshot
        (slow drift, and the spindle sensor's temperature coefficient).
    """

    workpiece: int
    material_factor: float
    coolant_pct: float
    force_factor: float
    vb_um: np.ndarray
    vb_end_um: float
    runout_um: np.ndarray
    sensitivity_mv_g: tuple[float, float]
    break_in: np.ndarray
    spindle_rise_k: np.ndarray
    rise_k: float
    sensor_gain: np.ndarray


def _check_position(tool: int, layer: int, rnd: int) -> None:
    for name, value, top in (("tool", tool, None), ("layer", layer, LAYERS_PER_TOOL),
                             ("round", rnd, ROUNDS_PER_LAYER)):
        if not isinstance(value, int | np.integer) or value < 1 or (
                top is not None and value > top):
            limit = f"1..{top}" if top else "a positive integer"
            raise ToolwatchError(f"{name} must be {limit}, got {value!r}")


def round_conditions(config: MillingConfig, tool: int, layer: int, rnd: int,
                     snapshots: int = 30, seed: int | None = None) -> RoundConditions:
    """The nuisances and the wear of one round cut, deterministic in ``seed``.

    Parameters
    ----------
    config : MillingConfig
    tool, layer, rnd : int
        1-based tool, layer and round cut (T1-T3, L1-L6, R1-R6 in [P]).
    snapshots : int
        Snapshots simulated in the round.
    seed : int, optional
        Default ``config.seed``.

    Returns
    -------
    RoundConditions
        Workpiece, material and coolant factors, wear per snapshot and after the round,
        runout and sensor sensitivities.
    """
    _check_position(tool, layer, rnd)
    seed = config.seed if seed is None else int(seed)
    g_layer = (tool - 1) * LAYERS_PER_TOOL + (layer - 1)
    workpiece = g_layer // config.layers_per_workpiece
    wp_rng = np.random.default_rng([seed, 101, workpiece])
    material = math.exp(config.material_cov * wp_rng.standard_normal())
    rd_rng = np.random.default_rng([seed, 102, tool, layer, rnd])
    material *= 1.0 + config.material_radial_cov * rd_rng.standard_normal()
    # coolant concentration: reflected random walk over all rounds of the experiment
    n_global = g_layer * ROUNDS_PER_LAYER + rnd
    steps = np.random.default_rng([seed, 103]).standard_normal(n_global)
    lo, hi = COOLANT_LIMITS_PCT
    conc = config.coolant_nominal_pct
    for step in steps:
        conc += config.coolant_drift_pct * step
        if conc < lo:
            conc = 2 * lo - conc
        if conc > hi:
            conc = 2 * hi - conc
    coolant = 1.0 - config.coolant_force_per_pct * (conc - config.coolant_nominal_pct)
    done = (layer - 1) * ROUNDS_PER_LAYER + (rnd - 1)
    mid = (np.arange(snapshots) * config.snapshot_every_s + 0.5 * config.snapshot_s)
    frac = mid / (snapshots * config.snapshot_every_s)
    vb, vb_end = _wear(config, tool, done + frac, done + 1.0, seed)
    runout = config.runout_um * np.random.default_rng([seed, 104, tool]).standard_normal(
        config.flutes)
    sens_rng = np.random.default_rng([seed, 105])
    tol = config.sensitivity_tolerance * sens_rng.standard_normal(2)
    sens = (config.spindle_sensitivity_mv_g * (1.0 + tol[0]),
            config.base_sensitivity_mv_g * (1.0 + tol[1]))
    # slow sensitivity drift: a random walk over the round cuts of the experiment
    walk = config.sensor_drift_per_round * np.random.default_rng([seed, 106]).standard_normal(
        (n_global, 2)).sum(axis=0)
    rise = spindle_rise(config, done + frac)
    gain = np.empty((snapshots, 2))
    gain[:, 0] = math.exp(walk[0]) * (
        1.0 + config.spindle_sensor_tc_per_k * config.housing_dt_ratio * rise)
    gain[:, 1] = math.exp(walk[1])
    if config.wear_constant_um is None:
        break_in = break_in_stage(done + frac)
    else:
        break_in = np.zeros(snapshots, dtype=bool)
    rise_mid = float(spindle_rise(config, done + 0.5))
    return RoundConditions(workpiece, material, conc, material * coolant, vb, vb_end,
                           runout, sens, break_in, rise, rise_mid, gain)


def _wear(config: MillingConfig, tool: int, s: np.ndarray, s_end: float, seed: int
          ) -> tuple[np.ndarray, float]:
    """Wear at the snapshots (``s`` round cuts done) and after the round: the curve, held
    constant (``wear_constant_um``) or frozen after a layer (``wear_freeze_after_layer``)."""
    if config.wear_constant_um is not None:
        return np.full(s.shape, float(config.wear_constant_um)), float(config.wear_constant_um)
    if config.wear_freeze_after_layer is not None:
        top = float(config.wear_freeze_after_layer * ROUNDS_PER_LAYER)
        s = np.minimum(s, top)
        s_end = min(s_end, top)
    return wear_curve(tool, s, seed), float(wear_curve(tool, s_end, seed))


def _speed_jitter(config: MillingConfig, n: int, dt: float,
                  rng: np.random.Generator) -> np.ndarray:
    """Spindle speed in rad/s: nominal times (1 + e), e an Ornstein-Uhlenbeck error.

    The error (std ``speed_jitter``, correlation time ``speed_jitter_tau_s``, Eq. S7) is
    drawn exactly on a 1-ms grid and interpolated linearly between (it varies over tens
    of milliseconds).
    """
    omega = 2.0 * math.pi * config.rpm / 60.0
    if config.speed_jitter == 0.0:
        return np.full(n, omega)
    step = 1e-3
    m = int(math.ceil(n * dt / step)) + 2
    rho = math.exp(-step / config.speed_jitter_tau_s)
    w = rng.standard_normal(m) * config.speed_jitter * math.sqrt(1.0 - rho * rho)
    w[0] = config.speed_jitter * rng.standard_normal()
    err = signal.lfilter([1.0], [1.0, -rho], w)
    return omega * (1.0 + np.interp(np.arange(n) * (dt / step), np.arange(m), err))


@dataclass(frozen=True)
class _Plan:
    """Per-configuration constants: the sensor and background filters."""

    sensor_sos: tuple[np.ndarray, np.ndarray]
    spindle_sos: np.ndarray
    floor_sos: np.ndarray

    @classmethod
    @functools.lru_cache(maxsize=8)
    def build(cls, config: MillingConfig) -> _Plan:
        fs_int = config.fs * config.oversample
        return cls(
            (sensor_sos(config.spindle_band_hz, fs_int),
             sensor_sos(config.base_band_hz, fs_int)),
            _unit_noise_sos(config.spindle_noise_band_hz, fs_int),
            _unit_noise_sos(config.floor_band_hz, fs_int),
        )


def _unit_noise_sos(band_hz: float, fs: float) -> np.ndarray:
    """Second-order low-pass scaled so that unit white noise comes out with unit rms."""
    sos = signal.butter(2, band_hz, fs=fs, output="sos")
    impulse = np.zeros(8192)
    impulse[0] = 1.0
    gain = math.sqrt(float(np.sum(signal.sosfilt(sos, impulse) ** 2)))
    sos[0, :3] /= gain
    return np.asarray(sos)


# The spindle sensor is mounted radially on the housing, the base sensor on the base;
# both single-axis at 45 deg between the feed (x) and normal (y) directions (assumed:
# Table I of [P] gives no orientation).
SENSOR_AXIS = (math.cos(math.pi / 4), math.sin(math.pi / 4))


def _snapshot(config: MillingConfig, plan: _Plan, struct: Structure, cond: RoundConditions,
              k: int, seed: int, tool: int, layer: int, rnd: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Voltages (spindle, base) at fs of snapshot ``k`` and its cutting force (N)."""
    fs_int = config.fs * config.oversample
    dt = 1.0 / fs_int
    n_run = int(round(config.run_in_s * config.fs)) * config.oversample
    n_snap = int(round(config.snapshot_s * config.fs)) * config.oversample
    n = n_run + n_snap
    rng = np.random.default_rng([seed, 200, tool, layer, rnd, k])
    omega = _speed_jitter(config, n, dt, rng)
    t0 = k * config.snapshot_every_s - config.run_in_s
    st, ex = config.immersion_angles()
    k_beta = 2.0 * math.tan(math.radians(config.helix_deg)) / config.diameter_mm
    f = cond.force_factor
    vb = float(cond.vb_um[k])
    kte, kre = edge_loads(config, vb)
    ext = np.empty((n, 4))
    background_forces(rng.standard_normal((4, n)), plan.spindle_sos, plan.floor_sos,
                      config.spindle_excitation_n, config.floor_excitation_n, config.pump_n,
                      2 * math.pi * config.pump_hz, rng.uniform(0, 2 * math.pi), t0, dt, ext)
    acc = np.zeros((n, 4))
    force = np.zeros((n, 2))
    integrate_cut(
        n, dt, (2 * math.pi * config.rpm / 60.0 * t0) % (2 * math.pi), omega,
        config.flutes, st, ex, k_beta, k_beta * config.axial_depth_mm,
        config.feed_mm_min / 60.0, cond.runout_um * 1e-3,
        config.ktc * f, config.krc * f, kte * f, kre * f,
        process_damping(config, vb) * cond.material_factor, config.pd_friction,
        struct.tool, struct.tool_sensor, struct.work, struct.work_sensor, struct.bearing,
        struct.bearing_table, ext, acc, force)
    volts = []
    noise_g = (config.spindle_noise_g, config.base_noise_g)
    n_out = n_snap // config.oversample
    noise = rng.standard_normal((2, n_out))
    v = np.empty(n)
    for i in range(2):
        sensitivity = cond.sensitivity_mv_g[i] * float(cond.sensor_gain[k, i])  # true, mV/g
        sensor_output(acc, 2 * i, SENSOR_AXIS[0], SENSOR_AXIS[1], plan.sensor_sos[i],
                      sensitivity * 1e-3 / G0, v)
        out = decimate(v, config.oversample)[n_run // config.oversample:]
        # sensor broadband resolution is specified over 1 Hz - 10 kHz [9]; sensor and
        # DAQ input noise are independent and white, so they add in variance
        white = noise_g[i] * math.sqrt(config.fs / 2.0 / 1.0e4) * sensitivity
        volts.append(out + math.hypot(white * 1e-3, config.daq_noise_v) * noise[i])
    return volts[0], volts[1], force[n_run:]


def _simulate_counts(config: MillingConfig, tool: int, layer: int, rnd: int,
                     snapshots: int, seed: int) -> tuple[np.ndarray, np.ndarray, float,
                                                         dict[str, Any]]:
    cond = round_conditions(config, tool, layer, rnd, snapshots, seed)
    plan = _Plan.build(config)
    struct = build_structure(config, cond.rise_k)
    us, ys = [], []
    f_peak = 0.0
    for k in range(snapshots):
        u, y, force = _snapshot(config, plan, struct, cond, k, seed, tool, layer, rnd)
        us.append(u)
        ys.append(y)
        f_peak = max(f_peak, float(np.max(np.hypot(force[:, 0], force[:, 1]))))
    static = static_forces(config, float(cond.vb_um[-1]))
    static_peak = float(np.max(np.hypot(static[:, 0], static[:, 1]))) * cond.force_factor
    if static_peak > 0.0 and f_peak > 5.0 * static_peak:
        logger.warning(
            "T%d L%d R%d: peak cutting force %.0f N is %.1f x the rigid-tool force: the "
            "cut is unstable (chatter) and the simulation leaves its validity range",
            tool, layer, rnd, f_peak, f_peak / static_peak)
    cu, lsb = quantise(np.concatenate(us), config.daq_range_v, config.daq_bits)
    cy, _ = quantise(np.concatenate(ys), config.daq_range_v, config.daq_bits)
    n_snap = int(round(config.snapshot_s * config.fs))
    meta: dict[str, Any] = {
        "format": FORMAT,
        "tool": tool, "layer": layer, "round": rnd,
        "vb_um": cond.vb_end_um,
        "rpm": config.rpm, "flutes": config.flutes, "seed": seed,
        "fs": config.fs,
        "tooth_passing_hz": config.tooth_passing_hz,
        "snapshots": snapshots,
        "snapshot_length_s": config.snapshot_s,
        "snapshot_every_s": config.snapshot_every_s,
        "snapshot_starts": [k * n_snap for k in range(snapshots)],
        "snapshot_times_s": [k * config.snapshot_every_s for k in range(snapshots)],
        "snapshot_vb_um": [float(v) for v in cond.vb_um],
        "workpiece": cond.workpiece,
        "material_factor": cond.material_factor,
        "coolant_pct": cond.coolant_pct,
        "runout_um": [float(r) for r in cond.runout_um],
        "spindle_sensitivity_mv_g": cond.sensitivity_mv_g[0],
        "base_sensitivity_mv_g": cond.sensitivity_mv_g[1],
        "lsb_v": lsb,
        "peak_force_n": f_peak,
        "break_in": bool(np.any(cond.break_in)),
        "snapshot_break_in": [bool(b) for b in cond.break_in],
        "break_in_rounds": BREAK_IN_END_ROUNDS,
        "spindle_rise_k": [float(r) for r in cond.spindle_rise_k],
        "structure_rise_k": cond.rise_k,
        "bearing_mode_hz": ([struct.tool_modes[config.bearing_mode].fn,
                             struct.tool_modes_y[config.bearing_mode].fn]
                            if config.bearing_mode is not None else None),
        "bearing_preload_n": _preload(config, struct.approach_m),
        "spindle_sensor_gain": [float(g) for g in cond.sensor_gain[:, 0]],
        "base_sensor_gain": [float(g) for g in cond.sensor_gain[:, 1]],
        "wear_constant_um": config.wear_constant_um,
        "wear_freeze_after_layer": config.wear_freeze_after_layer,
        "config_hash": config.config_hash(),
        "simulator_version": SIMULATOR_VERSION,
    }
    return cu, cy, lsb, meta


def _preload(config: MillingConfig, approach_m: float) -> float:
    """Axial preload (N) at a contact approach: ``Z sin(alpha) K_n delta^1.5``."""
    alpha = math.radians(config.bearing_contact_deg)
    return (config.bearing_balls * math.sin(alpha) * config.bearing_hertz_n_m15
            * approach_m**1.5)


def simulate_round(
    config: MillingConfig | None = None, tool: int = 1, layer: int = 1, round: int = 1,
    seed: int | None = None, snapshots: int = 30,
) -> tuple[np.ndarray, np.ndarray, float, dict[str, Any]]:
    """Simulate one round cut: the spindle (input) and base (output) voltages.

    Parameters
    ----------
    config : MillingConfig, optional
        Default ``MillingConfig()`` (the paper's cut).
    tool, layer, round : int
        1-based tool, layer (1-6) and round cut (1-6).
    seed : int, optional
        Default ``config.seed``. Same seed, same signals, bit for bit.
    snapshots : int
        Number of snapshots (the paper: 30, a 1-s snapshot every 5 s).

    Returns
    -------
    u, y : ndarray
        Spindle and base accelerometer voltages (V) as the DAQ records them (24-bit
        steps), the snapshots back to back: snapshot ``k`` is
        ``u[k * n : (k + 1) * n]`` with ``n = snapshot_s * fs``.
    fs : float
        Sampling rate in Hz.
    meta : dict
        Tool, layer, round, ``vb_um`` (wear after the round), the nuisances of the round
        and the snapshot layout (``snapshot_starts`` in samples, ``snapshot_times_s``
        in the round). Per snapshot: ``snapshot_vb_um`` (the wear),
        ``snapshot_break_in`` (wear still in its break-in stage; ``break_in`` for the
        round, ``break_in_rounds`` where the stage ends), ``spindle_rise_k`` (spindle
        warm-up), ``spindle_sensor_gain`` / ``base_sensor_gain`` (true / calibrated
        sensitivity). Per round: ``structure_rise_k``, ``bearing_mode_hz`` (x, y),
        ``bearing_preload_n``, ``wear_constant_um``, ``wear_freeze_after_layer``,
        ``config_hash``, ``simulator_version``.

    Notes
    -----
    Only the snapshots are simulated, each after ``config.run_in_s`` of run-in from rest
    so that it is in steady state; the 4 s between snapshots are not simulated.
    """
    config = MillingConfig() if config is None else config
    if not isinstance(snapshots, int) or snapshots < 1:
        raise ToolwatchError(f"snapshots must be a positive integer, got {snapshots!r}")
    seed = config.seed if seed is None else int(seed)
    cu, cy, lsb, meta = _simulate_counts(config, tool, layer, round, snapshots, seed)
    return cu * lsb, cy * lsb, config.fs, meta


def _tdms_value(value: Any) -> Any:
    if isinstance(value, list):
        return ",".join(f"{v:.6g}" if isinstance(v, float) else str(v) for v in value)
    if isinstance(value, np.generic):
        return value.item()
    return value


def write_round_tdms(path: Path, cu: np.ndarray, cy: np.ndarray, lsb: float,
                     meta: dict[str, Any]) -> None:
    """Write one round cut as an NI DAQmx-style TDMS file (int32 counts + scaling)."""
    from nptdms import ChannelObject, GroupObject, RootObject, TdmsWriter

    root = RootObject(properties={k: _tdms_value(v) for k, v in meta.items()
                                  if v is not None})
    group = GroupObject("accel", properties={"snapshot_length_s": meta["snapshot_length_s"]})
    channels = []
    for name, counts, sens in (("spindle", cu, meta["spindle_sensitivity_mv_g"]),
                               ("base", cy, meta["base_sensitivity_mv_g"])):
        props = {
            "wf_increment": 1.0 / meta["fs"], "wf_start_offset": 0.0, "wf_samples": counts.size,
            "unit_string": "V",
            "sensitivity_mV_per_g": float(sens),
            "NI_Scaling_Status": "unscaled", "NI_Number_Of_Scales": 1,
            "NI_Scale[0]_Scale_Type": "Linear",
            "NI_Scale[0]_Linear_Slope": float(lsb), "NI_Scale[0]_Linear_Y_Intercept": 0.0,
        }
        channels.append(ChannelObject("accel", name, counts, properties=props))
    tmp = Path(tempfile.mkstemp(suffix=".tdms.part", dir=path.parent)[1])
    try:
        with TdmsWriter(str(tmp)) as writer:
            writer.write_segment([root, group, *channels])
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _cached(path: Path, config_hash: str, snapshots: int) -> bool:
    if not path.exists():
        return False
    from nptdms import TdmsFile

    try:
        with TdmsFile.open(str(path)) as f:
            props = f.properties
            return (props.get("config_hash") == config_hash
                    and int(props.get("snapshots", -1)) == snapshots)
    except Exception:  # noqa: BLE001 - unreadable file: simulate it again
        return False


def _round_job(job: tuple[MillingConfig, int, int, int, int, int, str]) -> dict[str, Any]:
    config, tool, layer, rnd, snapshots, seed, out = job
    path = Path(out) / f"T{tool}_L{layer}_R{rnd}.tdms"
    if _cached(path, config.config_hash(), snapshots):
        from nptdms import TdmsFile

        with TdmsFile.open(str(path)) as f:
            vb = float(f.properties["vb_um"])
        return {"file": path.name, "tool": tool, "layer": layer, "round": rnd,
                "wear_um": vb, "cached": True, "bytes": path.stat().st_size}
    cu, cy, lsb, meta = _simulate_counts(config, tool, layer, rnd, snapshots, seed)
    write_round_tdms(path, cu, cy, lsb, meta)
    return {"file": path.name, "tool": tool, "layer": layer, "round": rnd,
            "wear_um": meta["vb_um"], "cached": False, "bytes": path.stat().st_size}


def simulate_experiment(
    out_dir: str | os.PathLike[str], tools: int = 3, layers: int = 6, rounds: int = 6,
    snapshots: int = 30, quick: bool = False, executor: _Mapper | None = None,
    config: MillingConfig | None = None, seed: int | None = None,
    progress: Callable[[int], None] | None = None,
    constant_wear_um: float | None = None, freeze_wear_after: int | None = None,
) -> Path:
    """Simulate the run-to-failure experiment; write one TDMS file per round cut.

    Parameters
    ----------
    out_dir : path
        Folder for the files ``T{tool}_L{layer}_R{round}.tdms`` and ``manifest.csv``.
    tools, layers, rounds : int
        Experiment size (the paper: 3 tools x 6 layers x 6 round cuts). Layers and rounds
        are taken from the start of each tool's life.
    snapshots : int
        Snapshots per round (the paper: 30).
    quick : bool
        Shorter snapshots (0.25 s) and 6 per round, for trying things out; the physics
        is the same.
    executor : object with ``map(fn, items, progress=...)``, optional
        E.g. ``toolwatch.parallel.get_executor("processes")``; default serial.
    config : MillingConfig, optional
    seed : int, optional
        Default ``config.seed``.
    progress : callable, optional
        Called with the number of round cuts just finished.
    constant_wear_um : float, optional
        Null experiment: the wear held at this VB (um) over the whole life, every
        nuisance and drift going on (sets ``config.wear_constant_um``).
    freeze_wear_after : int, optional
        Counterfactual: the wear follows its curve to the end of this layer (1..layers)
        and then stays (sets ``config.wear_freeze_after_layer``).

    Returns
    -------
    Path
        The manifest CSV (columns ``file, tool, layer, round, wear_um``).

    Notes
    -----
    A file already present with the same configuration hash and snapshot count is kept
    (cache); anything else is simulated and replaced atomically.
    """
    config = MillingConfig() if config is None else config
    for name, value, top in (("tools", tools, None), ("layers", layers, LAYERS_PER_TOOL),
                             ("rounds", rounds, ROUNDS_PER_LAYER),
                             ("snapshots", snapshots, None)):
        if not isinstance(value, int) or value < 1 or (top is not None and value > top):
            limit = f"1..{top}" if top else "a positive integer"
            raise ToolwatchError(f"{name} must be {limit}, got {value!r}")
    if constant_wear_um is not None and freeze_wear_after is not None:
        raise ToolwatchError(
            f"give either a constant wear ({constant_wear_um!r} um) or a freeze layer "
            f"({freeze_wear_after!r}), not both")
    if freeze_wear_after is not None and (
            isinstance(freeze_wear_after, bool) or not isinstance(freeze_wear_after, int)
            or not 1 <= freeze_wear_after <= layers):
        raise ToolwatchError(f"freeze layer must be 1..{layers} (the layers of the "
                             f"experiment), got {freeze_wear_after!r}")
    if constant_wear_um is not None:
        config = config.replace(wear_constant_um=constant_wear_um)
    if freeze_wear_after is not None:
        config = config.replace(wear_freeze_after_layer=freeze_wear_after)
    if quick:
        config = config.replace(snapshot_s=0.25)
        snapshots = min(snapshots, 6)
    seed = config.seed if seed is None else int(seed)
    if seed != config.seed:
        config = config.replace(seed=seed)
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise ToolwatchError(f"{out} is a file; give a folder for the simulated data")
    out.mkdir(parents=True, exist_ok=True)
    jobs = [(config, t, lay, r, snapshots, seed, str(out))
            for t in range(1, tools + 1) for lay in range(1, layers + 1)
            for r in range(1, rounds + 1)]
    if executor is None:
        results = []
        for job in jobs:
            results.append(_round_job(job))
            if progress is not None:
                progress(1)
    else:
        results = list(executor.map(_round_job, jobs, progress=progress))
    manifest = out / "manifest.csv"
    with manifest.open("w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(MANIFEST_COLUMNS)
        for row in results:
            writer.writerow([row["file"], row["tool"], row["layer"], row["round"],
                             f"{row['wear_um']:.2f}"])
    total = sum(r["bytes"] for r in results)
    logger.info("simulated %d round cuts (%d cached), %.1f MB in %s", len(results),
                sum(r["cached"] for r in results), total / 1e6, out)
    return manifest

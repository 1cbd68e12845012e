"""The discretised structure of one round cut: modes in x and y, the bearing mode."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from toolwatch.simulate._bearing import (
    bearing_excess_table,
    bearing_mode_stiffness,
    preload_approach,
    thermal_approach,
)
from toolwatch.simulate._config import MillingConfig, Mode
from toolwatch.simulate._kernel import discretise_modes

BEARING_TABLE_MAX_N = 20000.0  # bearing loads tabulated up to here, linear beyond
BEARING_TABLE_SIZE = 2048


@dataclass(frozen=True)
class Structure:
    """What ``integrate_cut`` needs of the structure, at one spindle temperature.

    Attributes
    ----------
    tool, work : ndarray (2, n_modes, 9)
        Discretised modes, x then y.
    tool_sensor, work_sensor : ndarray (2, n_modes)
        Sensor / cutting-point mode-shape ratios, x then y.
    bearing : ndarray (3,)
        Bearing mode index (-1: linear), lever, table step (N).
    bearing_table : ndarray (n,)
        Excess bearing deflection in m (``_bearing.bearing_excess_table``).
    tool_modes, tool_modes_y : tuple of Mode
        The tool modes as used (the bearing mode's stiffness at this temperature).
    approach_m : float
        Normal approach of each bearing contact (preload plus warm-up), m.
    """

    tool: np.ndarray
    tool_sensor: np.ndarray
    work: np.ndarray
    work_sensor: np.ndarray
    bearing: np.ndarray
    bearing_table: np.ndarray
    tool_modes: tuple[Mode, ...]
    tool_modes_y: tuple[Mode, ...]
    approach_m: float


def _warm(mode: Mode, k: float) -> Mode:
    """The mode with stiffness ``k`` and its modal mass kept (frequency moves)."""
    return Mode(fn=mode.fn * math.sqrt(k / mode.k), zeta=mode.zeta, k=k, sensor=mode.sensor)


def build_structure(config: MillingConfig, rise_k: float = 0.0,
                    linear_bearings: bool = False) -> Structure:
    """Discretise the structure for a spindle bearing temperature rise ``rise_k`` (K).

    Parameters
    ----------
    config : MillingConfig
    rise_k : float
        Spindle bearing temperature rise over the cold machine (``_bearing.spindle_rise``).
    linear_bearings : bool
        Keep the bearing mode at its linearised (zero-load) stiffness: the mechanism off.

    Returns
    -------
    Structure
    """
    dt = 1.0 / (config.fs * config.oversample)
    tool_x, tool_y = config.tool_modes, config.tool_modes_y
    approach = preload_approach(config) + thermal_approach(config, rise_k)
    ib = config.bearing_mode
    step = 1.0
    table = np.zeros(2)
    if ib is not None:
        kx, ky = bearing_mode_stiffness(config, tool_x[ib], tool_y[ib], approach)
        tool_x = tool_x[:ib] + (_warm(tool_x[ib], kx),) + tool_x[ib + 1:]
        tool_y = tool_y[:ib] + (_warm(tool_y[ib], ky),) + tool_y[ib + 1:]
        if not linear_bearings:
            step, table = bearing_excess_table(config, approach, BEARING_TABLE_MAX_N,
                                               BEARING_TABLE_SIZE)
    tool = np.stack([discretise_modes(tool_x, dt), discretise_modes(tool_y, dt)])
    work = np.stack([discretise_modes(config.work_modes, dt),
                     discretise_modes(config.work_modes_y, dt)])
    sens = [np.array([[m.sensor for m in modes] for modes in pair])
            for pair in ((tool_x, tool_y), (config.work_modes, config.work_modes_y))]
    bearing = np.array([-1.0 if ib is None or linear_bearings else float(ib),
                        config.bearing_lever, step])
    return Structure(tool, sens[0], work, sens[1], bearing, table, tool_x, tool_y, approach)


def linear_config(config: MillingConfig) -> MillingConfig:
    """The configuration with both wear paths at the harmonics off: x modes = y modes
    on both sides and linear bearings (the test's control)."""
    return config.replace(tool_modes_y=config.tool_modes, work_modes_y=config.work_modes,
                          bearing_mode=None)

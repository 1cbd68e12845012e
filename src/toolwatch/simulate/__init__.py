"""Physics-based milling run-to-failure simulator (the embedded default data).

A helical end mill cutting Ti-6Al-4V with mechanistic forces (cutting, edge, flank
wear land, process damping), regenerative chip thickness, tool/spindle and
workpiece/fixture modes coupled through the cut, flank wear growing over the tool's
life, the paper's sensors and a 24-bit DAQ. See ``docs/simulator.md`` for the model,
every parameter's source, and the file layout.

Configuration
-------------
MillingConfig         -- every parameter of the simulated experiment, with sources
Mode                  -- one structural mode (frequency, damping, stiffness, sensor ratio)
SIMULATOR_VERSION     -- version of the simulator's laws (part of the cache key)
source_hash           -- SHA-256 of the simulator's source (part of the cache key)

Simulation
----------
simulate_round        -- one round cut in memory: (u, y, fs, meta)
simulate_experiment   -- the run-to-failure experiment as TDMS files plus a manifest
round_conditions      -- the nuisances and wear of one round cut
RoundConditions       -- what round_conditions returns
wear_curve            -- flank wear VB over the tool's life (three stages)

Physics
-------
static_forces         -- rigid-tool cutting forces over one tooth period
spindle_rise          -- spindle bearing warm-up over a tool's life (shift)
oblique_coefficients  -- K_tc, K_rc from orthogonal cutting data
ti6al4v_coefficients  -- the Ti-6Al-4V orthogonal database of Budak et al. (1996)
"""

from toolwatch.simulate._bearing import spindle_rise
from toolwatch.simulate._config import SIMULATOR_VERSION, MillingConfig, Mode, source_hash
from toolwatch.simulate._experiment import (
    RoundConditions,
    round_conditions,
    simulate_experiment,
    simulate_round,
)
from toolwatch.simulate._forces import oblique_coefficients, static_forces, ti6al4v_coefficients
from toolwatch.simulate._wear import wear_curve

__all__ = [
    "SIMULATOR_VERSION",
    "MillingConfig",
    "Mode",
    "RoundConditions",
    "oblique_coefficients",
    "round_conditions",
    "simulate_experiment",
    "simulate_round",
    "source_hash",
    "spindle_rise",
    "static_forces",
    "ti6al4v_coefficients",
    "wear_curve",
]

"""Parameters of the milling run-to-failure simulator, each with its source.

Numbered sources are listed in ``docs/simulator.md``; "[P]" is the paper
(Gui et al., Sec. III.A), "assumed" marks a value chosen where no source fixed it.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

from toolwatch._errors import ToolwatchError

G0 = 9.80665  # standard gravity, m/s^2 (ISO 80000-3)
# Version of the simulator's laws (forces, wear, structure, nuisances): bumped by hand
# when a law changes. The cache key also holds a hash of the package's source, so an
# edit that forgets the bump still misses the cache.
SIMULATOR_VERSION = 3
ROUNDS_PER_LAYER = 6  # [P]
LAYERS_PER_TOOL = 6  # [P]


def source_hash(folder: str | Path | None = None) -> str:
    """SHA-256 of the simulator's source: every ``*.py`` file of ``folder`` by name.

    Parameters
    ----------
    folder : path, optional
        Default: this package (``toolwatch.simulate``).

    Returns
    -------
    str
        Hex digest over the file names and their bytes, in sorted name order.
    """
    if folder is None:
        return _package_source_hash()
    digest = hashlib.sha256()
    for path in sorted(Path(folder).glob("*.py")):
        digest.update(path.name.encode())
        digest.update(b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


@functools.lru_cache(maxsize=1)
def _package_source_hash() -> str:
    return source_hash(Path(__file__).parent)


@dataclass(frozen=True)
class Mode:
    """One structural mode, seen at the cutting point and at a sensor.

    Parameters
    ----------
    fn : float
        Natural frequency in Hz.
    zeta : float
        Modal damping ratio.
    k : float
        Modal stiffness at the cutting point in N/m (sets the modal mass ``k / wn^2``).
    sensor : float
        Mode-shape ratio sensor / cutting point: the sensor moves ``sensor`` times the
        cutting-point displacement of this mode.
    """

    fn: float
    zeta: float
    k: float
    sensor: float


# Tool/spindle side (spindle accelerometer): a spindle-housing mode, a holder/spindle-
# shaft mode and the end mill's bending mode, the usual three peaks of a tool-tip FRF of
# a solid end mill in a mid-size machining centre [5, 6]. Bending-mode stiffness from
# 3EI/L^3 of a 16 mm carbide shank (E = 600 GPa) at ~45 mm stick-out [6]; damping ratios
# 3-5 % [5]. Sensor ratios assumed (the housing sensor sees the spindle mode most, the
# tool mode least). Within these ranges the values were chosen so that the paper's
# production cut is stable (no chatter): the simulated stability limit of the sharp tool
# lies between 20 and 30 mm axial depth (docs/simulator.md).
TOOL_MODES: tuple[Mode, ...] = (
    Mode(fn=420.0, zeta=0.05, k=1.0e8, sensor=0.60),
    Mode(fn=1150.0, zeta=0.04, k=6.0e7, sensor=0.25),
    Mode(fn=2600.0, zeta=0.03, k=5.5e7, sensor=0.05),
)
# Workpiece/fixture/base side (base accelerometer): fixture-on-table rocking, workpiece-
# on-fixture and workpiece (cylinder) modes; frequency/damping ranges of clamped
# workpiece-fixture systems from [7]; values within those ranges, assumed.
WORK_MODES: tuple[Mode, ...] = (
    Mode(fn=290.0, zeta=0.05, k=2.0e8, sensor=0.80),
    Mode(fn=880.0, zeta=0.04, k=1.5e8, sensor=0.40),
    Mode(fn=2150.0, zeta=0.03, k=2.5e8, sensor=0.10),
)



def _stiffer(mode: Mode, fn: float) -> Mode:
    """The same mode (modal mass, damping ratio, sensor ratio) at frequency ``fn``."""
    return Mode(fn=fn, zeta=mode.zeta, k=mode.k * (fn / mode.fn) ** 2, sensor=mode.sensor)


# Direction-dependent structure (issue 12). Measured tool-point and fixture FRFs differ
# in x and y: natural frequencies 5-15 % apart are usual for the spindle head on its
# column and for fixtures [5] (Altintas' milling-stability examples give x and y modes
# of different frequency and stiffness [1]). The y (normal) modes below keep each x
# mode's modal mass, damping and sensor ratio and move its frequency: spindle housing
# +10.7 % (420 -> 465 Hz), fixture on table +13.8 % (290 -> 330 Hz), workpiece on
# fixture +9.1 % (880 -> 960 Hz). The spindle shaft on its bearings, the end mill and
# the cylindrical workpiece are axisymmetric, so their modes are the same in x and y.
# Values within the cited range, assumed. (A first choice also moved the shaft mode,
# -7.8 % in y; with it the paper's cut chattered by mode coupling, so the shaft was
# made axisymmetric as it physically is: a choice against the stability of the cut,
# made before any signal was looked at.)
TOOL_MODES_Y: tuple[Mode, ...] = (_stiffer(TOOL_MODES[0], 465.0), TOOL_MODES[1], TOOL_MODES[2])
WORK_MODES_Y: tuple[Mode, ...] = (
    _stiffer(WORK_MODES[0], 330.0), _stiffer(WORK_MODES[1], 960.0), WORK_MODES[2])


@dataclass(frozen=True)
class MillingConfig:
    """All parameters of the simulated experiment (defaults: the paper's cut).

    Every field carries its source in the comment beside it; ``docs/simulator.md``
    expands the numbered references. ``config_hash()`` identifies a configuration for
    the file cache of :func:`simulate_experiment`.
    """

    # --- cutting conditions [P]
    rpm: float = 2586.3
    flutes: int = 4
    diameter_mm: float = 16.0
    feed_mm_min: float = 1055.2
    radial_depth_mm: float = 1.6
    axial_depth_mm: float = 20.0
    # Down (climb) milling, as the dynamic (trochoidal-type) strategy of [P] uses; assumed.
    down_milling: bool = True
    # Helix angle of the CoroMill Plura end mill: not given in [P]; 30 deg assumed
    # (the helix of Altintas' end-mill examples [1]).
    helix_deg: float = 30.0
    # --- Ti-6Al-4V mechanistic coefficients (Eq. S1): from the orthogonal database of
    # Budak, Altintas & Armarego [2] (tau_s = 613 MPa, beta_a = 19.1 + 0.29 alpha_n,
    # r_c = (1.755 - 0.028 alpha_n) h^(0.331 - 0.0082 alpha_n)) through the oblique
    # transformation (`oblique_coefficients`) at the mean chip thickness of this cut,
    # rake 12 deg, helix 30 deg; edge coefficients as measured there.
    ktc: float = 1544.3  # N/mm^2
    krc: float = 219.4  # N/mm^2
    kte: float = 24.0  # N/mm [2]
    kre: float = 43.0  # N/mm [2]
    rake_deg: float = 12.0  # normal rake of the end mill; assumed (typical for Ti) [1]
    # --- flank wear land contact (Eq. S3): normal and shear stress on the wear land,
    # Waldorf/Smithey worn-tool model [3]: sigma0 = yield strength of annealed
    # Ti-6Al-4V (~880 MPa [13]), tau0 = its shear flow stress (tau_s of [2]);
    # plastic-zone length VB* assumed.
    wear_sigma0_mpa: float = 880.0
    wear_tau0_mpa: float = 613.0
    wear_plastic_mm: float = 0.05
    # --- process damping (Eq. S4): indentation coefficient K_sp of Ti-6Al-4V and the
    # Chiou-Liang/Budak-Tunc linear model C = K_sp b l_w^2 / (4 V) [4]; contact length
    # l_w = edge contact (hone) + VB.
    ksp_n_mm3: float = 3.0e4
    edge_contact_mm: float = 0.02
    pd_friction: float = 0.3  # Coulomb friction on the indented flank [4]
    # --- structure: modes in x (feed) and y (normal); see TOOL_MODES_Y above
    tool_modes: tuple[Mode, ...] = TOOL_MODES
    work_modes: tuple[Mode, ...] = WORK_MODES
    tool_modes_y: tuple[Mode, ...] = TOOL_MODES_Y
    work_modes_y: tuple[Mode, ...] = WORK_MODES_Y
    # --- spindle front bearings (issue 12): the tool-side mode `bearing_mode` (0-based;
    # None: linear) is the spindle shaft on a back-to-back pair of 15 deg angular-
    # contact ball bearings of the 70 mm bore class (7014 C type: 20 balls, pitch
    # diameter 90 mm), Hertzian ball-race contacts Q = K_n delta^1.5 (Jones; Harris
    # [16]), position (fixed) preload. K_n = 9e9 N/m^1.5: Hertz for a ~11 mm steel ball
    # in 52-53 % conformity grooves, inner plus outer contact [16]. Preload 600 N: the
    # "medium" class of this bearing size in precision-bearing catalogues (some
    # 0.3-1.2 kN from light to heavy) [17]. The bearings' share of the mode's compliance
    # at the cutting point is lever^2 / k_bearing, lever = 1 + a/L with the spindle-nose
    # overhang a about half the bearing span L (assumed) [18].
    bearing_mode: int | None = 1
    bearing_count: int = 2
    bearing_balls: int = 20
    bearing_contact_deg: float = 15.0
    bearing_hertz_n_m15: float = 9.0e9
    bearing_preload_n: float = 600.0
    bearing_pitch_mm: float = 90.0
    bearing_lever: float = 1.5
    # --- spindle warm-up over a shift (issue 12): each tool's life (36 round cuts of
    # 150 s, the spindle stopped `spindle_stop_s` after each while the wear is measured
    # [P]) is one shift from a cold machine. Bearing temperature rise: first order,
    # towards `spindle_warm_k` while running, towards 0 while stopped, time constant
    # `spindle_warm_tau_s`: spindle bearings warm by 10-20 K with time constants of
    # 0.5-1 h (Mayr et al. 2012 [19]). The inner ring runs warmer than the outer
    # (`bearing_ring_dt_ratio` of the rise, assumed [19, 20]), which raises the
    # position preload: each ball's normal approach grows by alpha (d_m / 2) dT_io
    # cos(contact angle), alpha = 11.7e-6 /K (bearing steel).
    round_cut_s: float = 150.0  # 30 snapshots every 5 s [P]
    spindle_stop_s: float = 300.0  # wear measured under the microscope (assumed) [P]
    spindle_warm_k: float = 15.0
    spindle_warm_tau_s: float = 1800.0
    bearing_ring_dt_ratio: float = 0.15
    bearing_expansion_per_k: float = 11.7e-6
    # Tool radial runout per tooth, standard deviation (shrink-fit holders <= 3 um TIR);
    # drawn once per tool. assumed from holder catalogue ranges [8].
    runout_um: float = 2.0
    # --- sensors and DAQ (Table I of [P], datasheets [9, 10])
    spindle_sensitivity_mv_g: float = 10.0  # PCB 356A02 [P]
    base_sensitivity_mv_g: float = 500.0  # PCB 356A17 [P]
    spindle_band_hz: tuple[float, float] = (1.0, 5000.0)  # [P] Table I
    base_band_hz: tuple[float, float] = (0.5, 3000.0)  # [P] Table I
    sensitivity_tolerance: float = 0.05  # calibration spread of the sensitivity [9]
    # Slow sensitivity drift (issue 12): a random walk over the round cuts of the whole
    # experiment (re-mounting, cable, ageing), 0.5 % per round cut, so about 3 % rms over
    # a tool's 36 rounds and 5 % over 108, within the +-5-10 % a shop sees over a sensor's
    # service (assumed; [9]); plus the temperature coefficient of the spindle sensor on
    # the warming housing (ceramic shear ICP sensors: of the order of 0.05-0.1 %/K over
    # their range [9]; 0.07 %/K assumed), the housing warming by half the bearing rise.
    sensor_drift_per_round: float = 0.005
    spindle_sensor_tc_per_k: float = 0.0007
    housing_dt_ratio: float = 0.5
    spindle_noise_g: float = 5e-4  # broadband resolution, g rms [9]
    base_noise_g: float = 5e-5  # broadband resolution, g rms [9]
    fs: float = 51200.0  # NI CompactDAQ rate [P]
    oversample: int = 1  # integration rate = oversample * fs (modes <= 3 kHz: 1 suffices)
    daq_range_v: float = 5.0  # NI 9234: +-5 V, 24-bit delta-sigma [10]
    daq_bits: int = 24
    daq_noise_v: float = 5e-5  # NI 9234 input noise, V rms [10]
    # --- nuisances named in [P]
    material_cov: float = 0.03  # workpiece-to-workpiece flow-stress spread (assumed)
    material_radial_cov: float = 0.01  # within-workpiece variation, outer -> inner (assumed)
    coolant_nominal_pct: float = 6.0  # emulsion concentration, typical 5-8 % [11]
    coolant_drift_pct: float = 0.4  # random-walk step per round cut (assumed)
    coolant_force_per_pct: float = 0.01  # relative force drop per % concentration [11]
    speed_jitter: float = 1e-3  # relative std of spindle speed (drive regulation) [12]
    speed_jitter_tau_s: float = 0.05  # correlation time of the speed error (assumed)
    # Background machine vibration enters as forces on each side and reaches the other
    # side only through the cutting zone: spindle drive/bearing excitation on the tool
    # side (broadband up to `spindle_noise_band_hz`), floor and coolant-pump vibration on
    # the workpiece side (below `floor_band_hz`, plus the pump line of a 4-pole motor at
    # 50 Hz mains). Amplitudes assumed, sized to idle-machine levels of about 0.2 g rms
    # at the spindle housing and 0.02 g rms at the base (docs/simulator.md).
    spindle_excitation_n: float = 1.8  # N rms per direction
    spindle_noise_band_hz: float = 5000.0
    floor_excitation_n: float = 1.3  # N rms per direction
    floor_band_hz: float = 500.0
    pump_hz: float = 24.6
    pump_n: float = 1.3  # N amplitude of the pump line on the workpiece side
    # --- experiment layout [P]
    layers_per_workpiece: int = 4  # six layers = one and a half workpieces [P]
    snapshot_s: float = 1.0  # [P] Sec. III.B
    snapshot_every_s: float = 5.0  # [P] Sec. III.B
    run_in_s: float = 0.1  # simulated before each snapshot to reach steady state
    seed: int = 0
    # --- null experiment and counterfactual: the wear held at ``wear_constant_um`` over
    # the whole life (training layers included), or following its curve to the end of
    # layer ``wear_freeze_after_layer`` and staying there; every nuisance and drift
    # (material, coolant, thermal, sensors) goes on. None: the wear curve.
    wear_constant_um: float | None = None
    wear_freeze_after_layer: int | None = None

    def __post_init__(self) -> None:
        positive = ("rpm", "diameter_mm", "feed_mm_min", "radial_depth_mm",
                    "axial_depth_mm", "fs", "snapshot_s", "daq_range_v")
        for name in positive:
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ToolwatchError(f"MillingConfig.{name} must be a positive number, "
                                     f"got {value!r}")
        if not isinstance(self.flutes, int) or self.flutes < 1:
            raise ToolwatchError(f"MillingConfig.flutes must be a positive integer, "
                                 f"got {self.flutes!r}")
        if self.radial_depth_mm > self.diameter_mm:
            raise ToolwatchError(
                f"radial depth {self.radial_depth_mm} mm exceeds the tool diameter "
                f"{self.diameter_mm} mm; use at most the diameter (slotting)")
        if not 0.0 < self.helix_deg < 60.0:
            raise ToolwatchError(f"helix_deg must be in (0, 60), got {self.helix_deg!r}")
        lag = self.axial_depth_mm * 2.0 * math.tan(math.radians(self.helix_deg)) / self.diameter_mm
        if lag + self.immersion_angles()[1] - self.immersion_angles()[0] >= 2 * math.pi:
            raise ToolwatchError(
                f"helix lag {lag:.2f} rad plus the immersion exceeds one revolution; "
                "reduce the axial depth or the helix angle")
        if not isinstance(self.oversample, int) or self.oversample < 1:
            raise ToolwatchError(f"oversample must be a positive integer, got "
                                 f"{self.oversample!r}")
        self._check_wear_override()
        if len(self.tool_modes_y) != len(self.tool_modes) or len(
                self.work_modes_y) != len(self.work_modes):
            raise ToolwatchError("tool_modes_y and work_modes_y must have as many modes as "
                                 "tool_modes and work_modes (one y mode per x mode)")
        for name in ("bearing_hertz_n_m15", "bearing_preload_n", "bearing_pitch_mm",
                     "round_cut_s", "spindle_warm_tau_s"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value > 0):
                raise ToolwatchError(f"MillingConfig.{name} must be a positive number, "
                                     f"got {value!r}")
        for name in ("spindle_stop_s", "spindle_warm_k", "bearing_ring_dt_ratio",
                     "bearing_expansion_per_k", "sensor_drift_per_round",
                     "spindle_sensor_tc_per_k", "housing_dt_ratio"):
            value = getattr(self, name)
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ToolwatchError(f"MillingConfig.{name} must be a non-negative number, "
                                     f"got {value!r}")
        for name in ("bearing_count", "bearing_balls"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ToolwatchError(f"MillingConfig.{name} must be a positive integer, "
                                     f"got {value!r}")
        if not 0.0 < self.bearing_contact_deg < 90.0:
            raise ToolwatchError(f"bearing_contact_deg must be in (0, 90), got "
                                 f"{self.bearing_contact_deg!r}")
        if not self.bearing_lever >= 1.0:
            raise ToolwatchError(f"bearing_lever (1 + overhang / bearing span) must be at "
                                 f"least 1, got {self.bearing_lever!r}")
        if self.bearing_mode is not None and (
                isinstance(self.bearing_mode, bool) or not isinstance(self.bearing_mode, int)
                or not 0 <= self.bearing_mode < len(self.tool_modes)):
            raise ToolwatchError(f"bearing_mode must be None or a tool-mode index "
                                 f"0..{len(self.tool_modes) - 1}, got {self.bearing_mode!r}")
        if self.snapshot_every_s < self.snapshot_s:
            raise ToolwatchError(
                f"snapshot_every_s ({self.snapshot_every_s}) is shorter than snapshot_s "
                f"({self.snapshot_s}); snapshots must not overlap")

    def _check_wear_override(self) -> None:
        vb, layer = self.wear_constant_um, self.wear_freeze_after_layer
        if vb is not None and layer is not None:
            raise ToolwatchError(
                f"give either a constant wear ({vb!r} um) or a freeze layer ({layer!r}), "
                "not both")
        if vb is not None and (isinstance(vb, bool) or not isinstance(vb, int | float)
                               or not math.isfinite(vb) or vb < 0):
            raise ToolwatchError(f"constant wear must be a finite, non-negative flank "
                                 f"wear VB in um, got {vb!r}")
        if layer is not None and (isinstance(layer, bool) or not isinstance(layer, int)
                                  or not 1 <= layer <= LAYERS_PER_TOOL):
            raise ToolwatchError(f"freeze layer must be 1..{LAYERS_PER_TOOL} (the layer "
                                 f"after which the wear stays), got {layer!r}")

    # ------------------------------------------------------------------ derived values
    @property
    def feed_per_tooth_mm(self) -> float:
        """Feed per tooth f_t = v_f / (n N) in mm."""
        return self.feed_mm_min / (self.rpm * self.flutes)

    @property
    def tooth_passing_hz(self) -> float:
        """Tooth passing frequency rpm / 60 x flutes (172.41 Hz for the paper's cut)."""
        return self.rpm / 60.0 * self.flutes

    @property
    def cutting_speed_mm_s(self) -> float:
        """Cutting speed V = pi D n / 60 in mm/s."""
        return math.pi * self.diameter_mm * self.rpm / 60.0

    def immersion_angles(self) -> tuple[float, float]:
        """Start and exit immersion angles (rad, from the y axis, clockwise) [1]."""
        width = math.acos(1.0 - 2.0 * self.radial_depth_mm / self.diameter_mm)
        if self.down_milling:
            return math.pi - width, math.pi
        return 0.0, width

    def mean_chip_thickness_mm(self) -> float:
        """Mean chip thickness f_t (cos phi_st - cos phi_ex) / (phi_ex - phi_st)."""
        st, ex = self.immersion_angles()
        return self.feed_per_tooth_mm * (math.cos(st) - math.cos(ex)) / (ex - st)

    def replace(self, **changes: Any) -> MillingConfig:
        """A copy with some fields changed (validated again)."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ToolwatchError(f"unknown MillingConfig field(s) {unknown}; see "
                                 "docs/simulator.md for the parameter list")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        """All fields as plain JSON types."""
        return asdict(self)

    def config_hash(self) -> str:
        """Short SHA-256 of every parameter and law (the file cache key).

        Covers all fields, ``SIMULATOR_VERSION`` and :func:`source_hash` of the
        simulator's package, so a changed parameter, law or line of the simulator never
        reuses files simulated before.
        """
        key = {"config": self.to_dict(), "version": SIMULATOR_VERSION,
               "source": source_hash()}
        text = json.dumps(key, sort_keys=True, default=list)
        return hashlib.sha256(text.encode()).hexdigest()[:16]

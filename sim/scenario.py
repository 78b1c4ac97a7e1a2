"""Experiment configuration, the paper's scenarios, and builders for both stations with their devices.

Scenarios (Sec. 6): `table1` (6.1, 70 bpm), `slave-sluggish` and `master-soft` (6.2), `dfr` (6.3,
direct force reflection with table1's heart and surgeon), `table2` (6.4, 150 bpm); and patients'
rhythms on table1's tuning (issue 16, docs/heart.md): `hrv`, `pvc`, `af`, `ramp`. Each is an
ExperimentConfig; any key can be overridden with `--set dotted.key=value`.
"""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, Field, ValidationError, model_validator

from common.config import (
    PRESETS,
    Bilateral,
    Frozen,
    HeartBand,
    Impedance,
    Scaling,
    Side,
    TrocarCompensation,
    deep_merge,
    describe_validation_error,
)
from common.dynamics import RobotDynamics
from common.errors import ConfigError
from common.linkmodel import LinkParams
from common.safety import SafetyConfig
from console.station import MASTER_SAFETY, PLANE_HOLD, ConsoleStation
from sim.heart import HeartConfig, HeartMotion
from sim.lab import LabDevice, PlantProfile, perturb_spec, set_armature
from sim.lab_plant import LabDriver, LabMaster, LabSlave
from sim.plant import SimMaster, SimSlave
from sim.replay import ReplaySurgeon, load_input
from sim.robots import MASTER, SLAVE
from sim.surgeon import Surgeon, SurgeonConfig
from sim.trocar import TrocarConfig, TrocarSlave
from slave_station.station import SLAVE_SAFETY, SlaveStation


class Tissue(Frozen):
    """Compliant tissue on the heart stage: a unilateral spring-damper (physical units)."""

    stiffness: float = Field(default=300.0, gt=0.0, le=1e5, description="[N/m]")
    damping: float = Field(default=3.0, ge=0.0, le=1e3, description="[N s/m]")
    surface_offset_m: float = Field(
        default=0.035,
        gt=0.0,
        le=0.2,
        description="rest surface ahead of the slave home along x [m]",
    )


class Plant(Frozen):
    """What the controllers do not know about a simulated robot."""

    param_error: float = Field(default=0.3, ge=0.0, lt=1.0, description="inertial error, relative")
    friction_viscous: float = Field(default=0.02, ge=0.0, le=10.0, description="[N m s/rad]")
    friction_coulomb: float = Field(default=0.01, ge=0.0, le=10.0, description="[N m]")
    disturbance: float = Field(default=0.01, ge=0.0, le=10.0, description="amplitude [N m]")
    force_noise: float = Field(default=0.005, ge=0.0, le=1.0, description="sensor noise std [N]")


class MasterSide(Side):
    plane_hold: Impedance = PLANE_HOLD
    plant: Plant = Plant(friction_viscous=0.002, friction_coulomb=0.002, disturbance=0.005)
    safety: SafetyConfig = MASTER_SAFETY


class SlaveSide(Side):
    plant: Plant = Plant(friction_viscous=0.03, friction_coulomb=0.02, disturbance=0.02)
    safety: SafetyConfig = SLAVE_SAFETY


class Teleop(Frozen):
    mode: Literal["braic", "dfr"] = "braic"
    passivity: Literal["none", "tdpa"] = Field(
        default="none", description="passivity layer over the link (common.passivity)"
    )


class Link(Frozen):
    """The link between the stations (common.linkmodel), the same figures in lockstep and live."""

    delay_ms: float = Field(default=0.0, ge=0.0, le=1000.0, description="one-way delay [ms]")
    jitter_ms: float = Field(default=0.0, ge=0.0, le=1000.0, description="uniform +- [ms]")
    loss: float = Field(default=0.0, ge=0.0, lt=1.0, description="loss probability")
    burst_len: float = Field(default=0.0, ge=0.0, le=1000.0, description="0: independent")

    @model_validator(mode="after")
    def _consistent(self) -> Link:
        self.params()  # raises ValueError naming the figures
        return self

    def params(self) -> LinkParams:
        return LinkParams(self.delay_ms, self.jitter_ms, self.loss, self.burst_len)


class ExperimentConfig(Frozen):
    """One simulated experiment. Required keys of the issue: duration_s, seed, heart.rate_bpm,
    heart.excursion_mm, tissue.stiffness, tissue.damping, master.impedance.m|c|k,
    slave.impedance.m|c|k, scaling.k_p, scaling.k_f, teleop.mode."""

    scenario: str = "custom"
    description: str = ""
    duration_s: float = Field(default=40.0, gt=0.0, le=3600.0)
    seed: int = Field(default=0, ge=0)
    dt: float = Field(default=0.001, gt=0.0, le=0.01, description="control period [s]")
    heart: HeartConfig = HeartConfig()
    tissue: Tissue = Tissue()
    surgeon: SurgeonConfig = SurgeonConfig()
    master: MasterSide
    slave: SlaveSide
    scaling: Scaling = Scaling()
    heart_band: HeartBand = HeartBand()
    teleop: Teleop = Teleop()
    link: Link = Link()
    plant: PlantProfile = PlantProfile()
    trocar: TrocarConfig = TrocarConfig()
    trocar_compensation: TrocarCompensation = TrocarCompensation()

    def bilateral(self) -> Bilateral:
        return Bilateral(
            name=self.scenario,
            master=Side(impedance=self.master.impedance, gains=self.master.gains),
            slave=Side(impedance=self.slave.impedance, gains=self.slave.gains),
            scaling=self.scaling,
            heart_band=self.heart_band,
            trocar_compensation=self.trocar_compensation,
        )


def _from_preset(name: str, rate_bpm: float, mode: str = "braic", description: str = "") -> dict:
    p = PRESETS[name]
    return {
        "description": description or p.description,
        "heart": {"rate_bpm": rate_bpm},
        "master": {
            "impedance": p.master.impedance.model_dump(),
            "gains": p.master.gains.model_dump(),
        },
        "slave": {"impedance": p.slave.impedance.model_dump(), "gains": p.slave.gains.model_dump()},
        "scaling": p.scaling.model_dump(),
        "heart_band": p.heart_band.model_dump(),
        "teleop": {"mode": mode},
        # approach to 30 mm short of contact then creep; retract far enough to leave the tissue
        "surgeon": {"approach_distance_m": 0.03, "retract_distance_m": 0.06},
    }


SCENARIOS: dict[str, dict] = {
    "table1": _from_preset("table1", 70.0, description="Sec. 6.1: Table 1 tuning, 70 bpm"),
    "slave-sluggish": _from_preset(
        "slave-sluggish", 70.0, description="Sec. 6.2: sluggish slave (omega_ns = 2 rad/s), 70 bpm"
    ),
    "master-soft": _from_preset(
        "master-soft", 70.0, description="Sec. 6.2: soft master (k_m = 1 N/m), 70 bpm"
    ),
    "dfr": deep_merge(
        _from_preset(
            "table1",
            70.0,
            "dfr",
            description="Sec. 6.3: direct force reflection, table1's heart; the surgeon also "
            "tries to move the hand with the tissue (manual compensation, gain 1/k_p)",
        ),
        # Sec. 6.3: "the operator/surgeon should compensate the oscillatory motion of the
        # beating-heart manually by trying to have the same motion in his hand": 1/k_p would
        # hold the tool still on the tissue (set it anew with a --set scaling.k_p)
        {"surgeon": {"manual_compensation": 1.0 / PRESETS["table1"].scaling.k_p}},
    ),
    "table2": _from_preset(
        "table2",
        150.0,
        description="Sec. 6.4: Table 2 tuning, 150 bpm (c_s = 1.468: zeta_s = 0.7 as Sec. 6.4 says; "
        "Table 2 prints 0.467)",
    ),
}
# A 10-minute session (issue 12 part 3): table1's tuning and heart, the task repeated until the run
# ends: approach, contact and hold (30 s), retract, idle (10 s), the hand moved back to its start
# with the clutch pressed (the slave holds), 1 s still, again.
SCENARIOS["session"] = deep_merge(
    _from_preset(
        "table1",
        70.0,
        description="A 10-minute session: repeated approach, hold, retract, idle, clutched "
        "reposition (table1 tuning, 70 bpm)",
    ),
    {
        "duration_s": 600.0,
        "surgeon": {"cycles": 1000, "hold_s": 30.0, "idle_s": 10.0, "reposition_s": 3.0},
    },
)
# Table 2 prints c_s = 0.467 N s/m, i.e. zeta_s = 0.22, while Sec. 6.4 says the models follow the
# procedure of Sec. 3.2 (zeta = 0.7), which gives c_s = 2 * 0.7 * sqrt(0.011 * 100) = 1.468: a
# dropped digit. The scenario uses 1.468; `--set slave.impedance.c=0.467` runs the printed value
# (measured: slave tracking error 2.7 mm at contact onset, 0.16 mm during the hold).
SCENARIOS["table2"]["slave"]["impedance"]["c"] = 2 * 0.7 * (0.011 * 100.0) ** 0.5


def _rhythm(description: str, heart: dict, **extra: object) -> dict:
    """table1's tuning and surgeon with a patient's rhythm (sim.heart; docs/heart.md)."""
    d = _from_preset("table1", float(heart.get("rate_bpm", 70.0)), description=description)
    d["heart"] = {"rate_bpm": 70.0, **heart}
    return deep_merge(d, extra)


# Issue 16: patients' rhythms, all on table1's tuning (band 60-100 bpm); parameters and sources in
# docs/heart.md. `ramp` leaves table1's band on purpose (the band monitor's case), and holds longer.
SCENARIOS.update(
    {
        "hrv": _rhythm(
            "table1 with resting short-term HRV (SDNN 50 ms, RMSSD 42 ms) and 3 mm respiration",
            {"sdnn_ms": 50.0, "rmssd_ms": 42.0, "respiration_mm": 3.0, "respiration_hz": 0.25},
        ),
        "pvc": _rhythm(
            "table1 with premature ventricular contractions (10 % of beats, coupling 0.55)",
            {"pvc_fraction": 0.1, "pvc_coupling": 0.55},
        ),
        "af": _rhythm(
            "table1 with atrial fibrillation (independent log-normal RR, mean 80 bpm, CV 0.2)",
            {"rate_bpm": 80.0, "af_cv": 0.2},
        ),
        "ramp": _rhythm(
            "table1 tuning, heart rate 60 bpm ramped to 150 bpm over 30 s (15-45 s), as under a drug",
            {"rate_bpm": 60.0, "rate_schedule": [[0.0, 60.0], [15.0, 60.0], [45.0, 150.0]]},
            duration_s=60.0,
            surgeon={"hold_s": 45.0},
        ),
    }
)

# Issue 16 part 4: a trocar on the slave's instrument (sim.trocar: LuGre, F_c = 1 N, F_s = 1.5 N),
# the force sensor at the wrist (before the trocar). The surgeon first works the tool out and in
# through the port (two 30 mm strokes of the intent, back first, 3 s each), the free
# motion the slave station identifies f_fric from; `--set trocar_compensation.enabled=true` takes
# it out of the force in Eqs. (8) and (9) (Sec. 6.5.2).
SCENARIOS["trocar"] = _rhythm(
    "table1 with 1 N trocar friction on the slave's instrument, sensor before the trocar",
    {},
    trocar={"enabled": True},
    surgeon={
        "start_delay_s": 7.0,
        "probe_amplitude_m": -0.03,
        "probe_period_s": 3.0,
        "contact_timeout_s": 25.0,
    },
    duration_s=50.0,
)


def _valid_keys(
    model: type[BaseModel], path: list[str]
) -> tuple[type[BaseModel] | None, list[str]]:
    """Walk a dotted path through pydantic fields; return the model at the failing level and its keys."""
    current: type[BaseModel] = model
    for i, part in enumerate(path):
        fields = current.model_fields
        if part not in fields:
            return current, sorted(fields)
        ann = fields[part].annotation
        if i < len(path) - 1:
            if isinstance(ann, type) and issubclass(ann, BaseModel):
                current = ann
            else:
                return None, []
    return None, []


def parse_override(item: str) -> tuple[list[str], Any]:
    """'a.b.c=value' -> (['a','b','c'], value parsed as TOML (number, bool, list, string))."""
    if "=" not in item:
        raise ConfigError(f"--set {item!r}: expected dotted.key=value")
    key, raw = item.split("=", 1)
    path = [p for p in key.strip().split(".") if p]
    if not path:
        raise ConfigError(f"--set {item!r}: empty key")
    _moved(".".join(path))
    bad_model, keys = _valid_keys(ExperimentConfig, path)
    if bad_model is not None:
        raise ConfigError(f"unknown key {key.strip()!r}; valid keys here: {', '.join(keys)}")
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return path, value


MOVED_KEYS = {"teleop.link_delay_ms": "link.delay_ms"}  # old key -> the key that replaced it


def _moved(key: str) -> None:
    if key in MOVED_KEYS:
        raise ConfigError(f"{key} is now {MOVED_KEYS[key]} (the link model's one-way delay [ms])")


def _check_keys(data: dict, model: type[BaseModel], prefix: str = "") -> None:
    for k, v in data.items():
        _moved(prefix + k)
        if k not in model.model_fields:
            raise ConfigError(
                f"unknown key {prefix + k!r}; valid keys here: {', '.join(sorted(model.model_fields))}"
            )
        ann = model.model_fields[k].annotation
        if isinstance(v, dict) and isinstance(ann, type) and issubclass(ann, BaseModel):
            _check_keys(v, ann, f"{prefix}{k}.")


def load_config(
    name_or_path: str | None, overrides: list[str] | tuple[str, ...] = ()
) -> ExperimentConfig:
    """A named scenario or a TOML file (e.g. from `bht tune --design`), plus dotted overrides."""
    if name_or_path is None:
        name_or_path = "table1"
    if name_or_path in SCENARIOS:
        data = deep_merge({"scenario": name_or_path}, SCENARIOS[name_or_path])
    else:
        p = Path(name_or_path)
        if p.suffix != ".toml" and not p.exists():
            raise ConfigError(
                f"unknown scenario {name_or_path!r}; valid scenarios: {', '.join(SCENARIOS)} "
                "(or a path to a .toml config)"
            )
        try:
            file_data = tomllib.loads(p.read_text())
        except FileNotFoundError:
            raise ConfigError(f"config file {str(p)!r} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(f"config file {str(p)!r} is not valid TOML: {exc}") from None
        _check_keys(file_data, ExperimentConfig)
        base = deep_merge({"scenario": p.stem}, SCENARIOS["table1"])
        data = deep_merge(base, file_data)
    for item in overrides:
        path, value = parse_override(item)
        node = data
        for part in path[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {item!r}: {part!r} is not a table")
        node[path[-1]] = value
    try:
        return ExperimentConfig.model_validate(data)
    except ValidationError as exc:
        raise ConfigError(describe_validation_error(exc)) from None


# ---------------------------------------------------------------------------------------------
# Builders: the same station classes the distributed processes run.
# ---------------------------------------------------------------------------------------------
def _rng(cfg: ExperimentConfig, stream: int) -> np.random.Generator:
    return np.random.default_rng([cfg.seed, stream])


def master_dynamics() -> RobotDynamics:
    return RobotDynamics.from_mjcf(MASTER.mjcf, MASTER.ee_site, MASTER.task_axes, damping=0.05)


def slave_dynamics() -> RobotDynamics:
    return RobotDynamics.from_mjcf(SLAVE.mjcf, SLAVE.ee_site, SLAVE.task_axes, damping=0.05)


# The plant's own bodies on the lab profile: links whose length is miscalibrated (the child body
# at the link's end moves) and bodies whose centre of mass and inertia shape differ.
MASTER_LINKS, MASTER_BODIES = ("forearm", "stylus"), ("turret", "upper_arm", "forearm")
SLAVE_LINKS, SLAVE_BODIES = ("link2", "tip_body"), ("link1", "link2", "tool")


def _lab_edit(lab: LabDevice, rng, links, bodies, joints):
    def edit(spec) -> None:
        perturb_spec(spec, lab.model_error, rng, links, bodies)
        set_armature(spec, joints, lab.armature)

    return edit


def build_console(cfg: ExperimentConfig) -> tuple[ConsoleStation, SimMaster | LabDriver]:
    """The console station and its simulated master (with the surgeon's hand) for `cfg`."""
    device = master_device(cfg)
    return build_station("console", cfg, device), device  # type: ignore[return-value]


def master_device(cfg: ExperimentConfig, hand=None) -> SimMaster | LabDriver:  # type: ignore[no-untyped-def]
    """The simulated master of `cfg.plant.profile`: the ideal MuJoCo plant, or the lab plant
    behind its driver (encoders, velocity filter, force sensor, actuation delay).

    hand: what moves the hand, ``hand(home) -> surgeon`` (sim.hand_input: a person at the
    viewer or a 3-D mouse); default the scripted surgeon, or the recorded input of
    ``cfg.surgeon.replay``. A hand with ``bind(device)`` is given the device (its presence
    switch)."""
    rng = _rng(cfg, 1)
    p = cfg.master.plant
    kwargs = dict(
        fv=p.friction_viscous,
        fc=p.friction_coulomb,
        disturbance=p.disturbance,
        noise_n=p.force_noise,
        hand_mass=cfg.surgeon.hand_mass_kg,
    )
    sight = None
    if cfg.surgeon.manual_compensation > 0.0:  # the surgeon watches the same heart (stream 5)
        heart = HeartMotion(cfg.heart, _rng(cfg, 5))
        sight = lambda t: heart.state(t)[0]  # noqa: E731
    surgeon = lambda home: Surgeon(cfg.surgeon, _rng(cfg, 2), cfg.dt, home, sight)  # noqa: E731
    if cfg.surgeon.replay is not None:  # a recorded input (sim.replay) instead of the script
        rec = load_input(cfg.surgeon.replay, cfg.dt)
        surgeon = lambda home: ReplaySurgeon(rec)  # noqa: E731
    if hand is not None:
        surgeon = hand
    if cfg.plant.profile == "lab":
        lab = cfg.plant.master
        edit = _lab_edit(lab, _rng(cfg, 9), MASTER_LINKS, MASTER_BODIES, MASTER.joints)
        plant = LabMaster(
            surgeon,
            cfg.dt,
            rng,
            edit=edit,
            substeps=cfg.plant.substeps,
            grip=cfg.plant.grip,
            lab=lab,
            **kwargs,
        )
        device: SimMaster | LabDriver = LabDriver(
            plant, lab, 3, cfg.plant.actuation_delay_ticks, _rng(cfg, 7)
        )
    else:
        device = SimMaster(surgeon, cfg.dt, rng, **kwargs)
    if hasattr(device.surgeon, "bind"):
        device.surgeon.bind(device)
    return device


def build_slave(cfg: ExperimentConfig) -> tuple[SlaveStation, SimSlave | LabDriver]:
    """The slave station and its simulated robot (with heart and tissue) for `cfg`."""
    device = slave_device(cfg)
    return build_station("slave", cfg, device), device  # type: ignore[return-value]


def slave_device(cfg: ExperimentConfig) -> SimSlave | LabDriver:
    """The simulated slave of `cfg.plant.profile` (ideal, or lab behind its driver)."""
    rng = _rng(cfg, 4)
    heart = HeartMotion(cfg.heart, _rng(cfg, 5))
    t = cfg.tissue
    p = cfg.slave.plant
    kwargs = dict(
        tissue_k=t.stiffness,
        tissue_c=t.damping,
        surface_offset=t.surface_offset_m,
        fv=p.friction_viscous,
        fc=p.friction_coulomb,
        disturbance=p.disturbance,
        noise_n=p.force_noise,
    )
    if cfg.trocar.enabled and cfg.plant.profile != "lab":
        raise ConfigError("trocar.enabled = true needs plant.profile = 'lab' (sim.trocar)")
    if cfg.plant.profile == "lab":
        lab = cfg.plant.slave
        edit = _lab_edit(lab, _rng(cfg, 10), SLAVE_LINKS, SLAVE_BODIES, SLAVE.joints)
        if cfg.trocar.enabled:
            kwargs["trocar"] = cfg.trocar
        cls = TrocarSlave if cfg.trocar.enabled else LabSlave
        plant = cls(heart, cfg.dt, rng, edit=edit, substeps=cfg.plant.substeps, lab=lab, **kwargs)
        return LabDriver(plant, lab, 2, cfg.plant.actuation_delay_ticks, _rng(cfg, 8))
    return SimSlave(heart, cfg.dt, rng, **kwargs)


def build_station(role: str, cfg: ExperimentConfig, device) -> ConsoleStation | SlaveStation:  # type: ignore[no-untyped-def]
    """The station of `role` for any device (the simulated one or a driver's, docs/devices.md).

    The station's task-frame origin: the tool position, through the station's own kinematics, of
    the device's encoder angles when it offers them without a reading (`angles()`: the lab
    driver, as on hardware); else the device's `home` (the ideal simulated robots); else the
    tool position of its first reading.
    """
    dyn, p, seed_stream = (
        (master_dynamics(), cfg.master.plant, 3)
        if role == "console"
        else (slave_dynamics(), cfg.slave.plant, 6)
    )
    angles = getattr(device, "angles", None)
    if angles is not None:
        home = dyn.task_position(angles())
    else:
        home = getattr(device, "home", None)
        if home is None:
            home = dyn.task_position(device.read().q)
    beta0 = dyn.with_parameter_error(_rng(cfg, seed_stream), p.param_error)
    if role == "console":
        return ConsoleStation(
            cfg.bilateral(), dyn, beta0, cfg.dt, home, cfg.teleop.mode, cfg.master.plane_hold,
            cfg.master.safety, cfg.teleop.passivity,
        )  # fmt: skip
    return SlaveStation(
        cfg.bilateral(), dyn, beta0, cfg.dt, home, cfg.teleop.mode, cfg.slave.safety,
        cfg.teleop.passivity,
    )  # fmt: skip

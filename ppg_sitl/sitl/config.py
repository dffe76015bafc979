"""The SITL vehicle's configuration: :class:`SitlConfig` and building its pieces from it.

A :class:`SitlConfig` is plain data (what ``ppg-sitl run`` parsed, or what a
test or ``fly`` set).  :func:`build_sim` makes the simulation it names (the
model, or a stand-in ``MODULE:FACTORY``), :func:`load_autopilot` the autopilot
slot; a configuration they cannot honour raises :class:`SitlConfigError`.
"""

from __future__ import annotations

import importlib
import logging
from dataclasses import dataclass, field

from ppg_sitl.config.defaults import DEFAULT_HOME
from ppg_sitl.sitl.mavlink.dialect import mavlink as M

log = logging.getLogger("ppg_sitl.sitl.process")

GCS_PORT = 14550  #: the ground station's port on 127.0.0.1 (QGroundControl, MAVProxy)
API_PORT_BASE = 14540  #: the API (MAVSDK) port of instance 0; instance N uses +N

__all__ = ["API_PORT_BASE", "DEFAULT_HOME", "GCS_PORT", "SitlConfig", "SitlConfigError", "build_sim",
           "load_autopilot", "load_factory"]


class SitlConfigError(ValueError):
    """A configuration the vehicle cannot start with (bad parameter, unknown sim or autopilot)."""


@dataclass
class SitlConfig:
    vehicle: str = "default"
    home: tuple = DEFAULT_HOME
    seed: int = 0
    instance: int = 0
    speedup: float = 1.0  #: math.inf = as fast as possible (lock-step)
    gcs: tuple | None = ("127.0.0.1", GCS_PORT)
    api: tuple | None = None  #: default 127.0.0.1:14540+instance
    outs: list = field(default_factory=list)
    log_dir: str = "."
    tlog: bool = True
    truth_log: bool = False
    autopilot: str | None = "bundled"
    mav_type: int = M.MAV_TYPE_PARAFOIL
    duration_s: float | None = None  #: stop after this much simulated time
    sim: str = "model"  #: "model" (ppg_sitl.sim.simulation) or a stand-in's "MODULE:FACTORY"
    start_agl_m: float = 150.0  #: start height above home ground, in trimmed glide
    signing_key: bytes | None = None  #: MAVLink 2 signing key (32 bytes)
    signing_allow_unsigned: bool = False  #: with a key, still accept unsigned packets
    params: dict = field(default_factory=dict)  #: parameter values set at start (name -> value)
    start_disarmed: bool = False  #: the autopilot starts disarmed (motor off) instead of armed

    @property
    def sysid(self) -> int:
        return self.instance + 1

    def remotes(self) -> list[tuple[str, int]]:
        """The UDP peers to talk to, in order, without repeats: GCS, API, the --out ones."""
        remotes = []
        if self.gcs:
            remotes.append(tuple(self.gcs))
        api = self.api_address()
        if api[1] > 0:
            remotes.append(api)
        remotes.extend(tuple(o) for o in self.outs)
        return list(dict.fromkeys(remotes))

    def api_address(self) -> tuple[str, int]:
        """The API endpoint (port 0: none)."""
        return tuple(self.api) if self.api is not None else ("127.0.0.1", API_PORT_BASE + self.instance)


def load_factory(spec: str, default_attr: str, what: str):
    """The callable named by ``MODULE[:CALLABLE]``; SitlConfigError if there is none."""
    modname, _, attr = spec.partition(":")
    try:
        mod = importlib.import_module(modname)
    except ImportError as exc:
        raise SitlConfigError(f"{what} {spec!r}: cannot import {modname!r} ({exc})") from None
    f = getattr(mod, attr or default_attr, None)
    if not callable(f):
        raise SitlConfigError(f"{what} {spec!r}: {modname} has no callable {attr or default_attr!r}")
    return f


def build_sim(cfg: SitlConfig, vehicle):
    """The simulation ``cfg.sim`` names, started at ``cfg.home`` + ``cfg.start_agl_m``."""
    if cfg.sim != "model":  # a stand-in "MODULE:FACTORY" (tests, benchmarks)
        factory = load_factory(cfg.sim, "create_sim", "--sim")
        return factory(vehicle, home=tuple(cfg.home), seed=cfg.seed, start_agl_m=cfg.start_agl_m)
    from ppg_sitl.analysis.trim import TrimError
    from ppg_sitl.sim.simulation import Simulation

    try:
        return Simulation(vehicle, home=tuple(cfg.home), start_agl_m=cfg.start_agl_m, seed=cfg.seed)
    except TrimError as exc:
        raise SitlConfigError(f"no trimmed start at the home and start height: {exc}") from None


def load_autopilot(spec: str | None, process):
    """``None``: nothing; ``"bundled"``: the project's autopilot if installed; ``module:factory``."""
    if not spec:
        return None
    if spec == "bundled":
        try:
            mod = importlib.import_module("autopilot")
        except ImportError:
            log.info("no bundled autopilot installed: actuators from RC / servo / HIL inputs")
            return None
        factory = getattr(mod, "create_autopilot", None)
        if factory is None:
            log.info("bundled autopilot has no create_autopilot(): not plugged in")
            return None
        return factory(process)
    return load_factory(spec, "create_autopilot", "--autopilot")(process)

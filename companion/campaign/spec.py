"""Campaign file (YAML, version 1) -> frozen `CampaignSpec`; flight parameters per index.

Every flight index draws its conditions from ``numpy.random.default_rng([seed, index])``, the
same for every controller (common random numbers: controllers are compared on identical
conditions, so paired differences are meaningful), and each flight is deterministic from them.
Keys are documented in docs/campaign.md.
"""

from __future__ import annotations

import hashlib
import json
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from companion.errors import MissionError
from companion.mission.convert import Section, boolean, choice, fail, integer, num, optional
from companion.mission.schema import LAWS

Range = tuple[float, float]


@dataclass(frozen=True, slots=True)
class Ranges:
    """Uniform ranges of the swept conditions (see docs/campaign.md)."""

    wind_scale: Range = (0.0, 2.0)            # x the mission's paper wind (force and torque)
    turbulence_scale: Range = (0.0, 1.0)      # x dryden_like_wind's default sigmas
    gust_scale: Range = (0.0, 1.0)            # x gust_wind's default amplitudes
    mass_factor: Range = (0.8, 1.2)           # plant mass / the controllers' model mass
    estimator_scale: Range = (0.0, 1.5)       # x the PX4-EKF-like error stds
    ideal_estimate_fraction: float = 0.2      # share of flights with the ideal estimate
    setpoint_delay_s: Range = (0.0, 0.08)
    start_heading_spread_deg: float = 30.0    # boot heading: mission's +- U(0, spread)
    rotor_thrust_loss: Range = (0.1, 0.3)     # thrust one rotor of one vehicle loses
    rotor_loss_fraction: float = 0.5          # share of flights with that rotor loss


@dataclass(frozen=True, slots=True)
class CampaignSpec:
    """A validated campaign file: the mission, controllers, flights per controller, ranges."""

    name: str
    mission_path: str                         # resolved, absolute
    controllers: tuple[str, ...]
    flights_per_controller: int
    seed: int
    flight_duration_limit_s: float | None     # truncate every flight (smoke campaigns)
    ranges: Ranges
    # fly each work item as `companion fly --sitl --lockstep` (the sim_bridge plant in its own
    # process, the companion through MAVLink) instead of in-process: `--sitl` on the command
    # line, part of the digest so a resumed campaign cannot mix the two
    sitl: bool = False

    def digest(self) -> str:
        """Identity of the campaign: results written for another digest are not reused."""
        d = asdict(self)
        if not self.sitl:       # in-process campaigns keep the digest they had before --sitl
            del d["sitl"]
        d["mission_sha256"] = hashlib.sha256(Path(self.mission_path).read_bytes()).hexdigest()
        return hashlib.sha256(json.dumps(d, sort_keys=True).encode()).hexdigest()[:16]

    def flights(self) -> list[dict[str, Any]]:
        """Return every work item, each a plain dict (sent to Dask workers).

        Index-major: a campaign cut short (``--max-flights``, an interruption) holds complete
        pairs.
        """
        out = []
        for k in range(self.flights_per_controller):
            for law in self.controllers:
                out.append(dict(flight_id=f"{law}-{k:05d}", controller=law, index=k,
                                mission_path=self.mission_path,
                                duration_limit_s=self.flight_duration_limit_s,
                                **draw_conditions(self.seed, k, self.ranges),
                                # only when set: in-process items stay as they were
                                **({"sitl": True} if self.sitl else {})))
        return out


def draw_conditions(seed: int, index: int, r: Ranges) -> dict[str, Any]:
    """Draw the conditions of flight ``index`` (identical for every controller)."""
    rng = np.random.default_rng([int(seed), int(index)])

    def u(rg: Range) -> float:
        return float(rng.uniform(rg[0], rg[1]))

    ideal = bool(rng.uniform() < r.ideal_estimate_fraction)
    est = u(r.estimator_scale)
    c: dict[str, Any] = dict(
        flight_seed=int(rng.integers(0, 2**31 - 1)),
        wind_scale=u(r.wind_scale), turbulence_scale=u(r.turbulence_scale),
        gust_scale=u(r.gust_scale), mass_factor=u(r.mass_factor),
        estimator="ideal" if ideal else "ekf", estimator_scale=0.0 if ideal else est,
        setpoint_delay_s=u(r.setpoint_delay_s))
    c["heading_offsets_deg"] = [float(v) for v in rng.uniform(-r.start_heading_spread_deg,
                                                              r.start_heading_spread_deg, 8)]
    # drawn after everything above and always, so the earlier conditions of an index do not
    # depend on these ranges
    lossy = bool(rng.uniform() < r.rotor_loss_fraction)
    loss = u(r.rotor_thrust_loss)
    c.update(rotor_loss=loss if lossy else 0.0,
             rotor_loss_vehicle=int(rng.integers(0, 8)), rotor_loss_motor=int(rng.integers(0, 4)))
    return c


def _range(lo: float, hi: float):
    def conv(value: Any, path: str) -> Range:
        if not (isinstance(value, (list, tuple)) and len(value) == 2):
            raise fail(path, "must be [low, high]", value)
        a = num(ge=lo, le=hi)(value[0], f"{path}[0]")
        b = num(ge=lo, le=hi)(value[1], f"{path}[1]")
        if a > b:
            raise fail(path, "low must be <= high", value)
        return (a, b)
    return conv


def _controllers(value: Any, path: str) -> tuple[str, ...]:
    if not (isinstance(value, list) and value):
        raise fail(path, f"must be a non-empty list of {', '.join(LAWS)}", value)
    out = tuple(choice(LAWS)(v, f"{path}[{i}]") for i, v in enumerate(value))
    if len(set(out)) != len(out):
        raise fail(path, "lists a controller twice", value)
    return out


def load_campaign(path: str | Path) -> CampaignSpec:
    """Read and validate a campaign file; errors name the key path."""
    path = Path(path)
    try:
        raw = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise MissionError("(document)", f"{path}: not valid YAML: {exc}") from exc
    s = Section(raw, "")
    version = s.get("version", integer(ge=1, le=1))
    del version
    name = s.get("name", lambda v, p: str(v), path.stem)
    mission = s.get("mission", lambda v, p: str(v))
    mission_path = (path.parent / mission).resolve()
    if not mission_path.is_file():
        raise fail("mission", f"no such file {mission_path}", mission)
    rs = Section(s.raw("ranges", {}) or {}, "ranges")
    d = Ranges()
    ranges = Ranges(
        wind_scale=rs.get("wind_scale", _range(0.0, 5.0), d.wind_scale),
        turbulence_scale=rs.get("turbulence_scale", _range(0.0, 5.0), d.turbulence_scale),
        gust_scale=rs.get("gust_scale", _range(0.0, 5.0), d.gust_scale),
        mass_factor=rs.get("mass_factor", _range(0.5, 1.5), d.mass_factor),
        estimator_scale=rs.get("estimator_scale", _range(0.0, 5.0), d.estimator_scale),
        ideal_estimate_fraction=rs.get("ideal_estimate_fraction", num(ge=0.0, le=1.0),
                                       d.ideal_estimate_fraction),
        setpoint_delay_s=rs.get("setpoint_delay_s", _range(0.0, 0.5), d.setpoint_delay_s),
        start_heading_spread_deg=rs.get("start_heading_spread_deg", num(ge=0.0, le=180.0),
                                        d.start_heading_spread_deg),
        rotor_thrust_loss=rs.get("rotor_thrust_loss", _range(0.0, 0.5), d.rotor_thrust_loss),
        rotor_loss_fraction=rs.get("rotor_loss_fraction", num(ge=0.0, le=1.0),
                                   d.rotor_loss_fraction))
    rs.close()
    spec = CampaignSpec(
        name=name, mission_path=str(mission_path),
        controllers=s.get("controllers", _controllers, LAWS),
        flights_per_controller=s.get("flights_per_controller", integer(ge=1, le=100000)),
        seed=s.get("seed", integer(ge=0, le=2**31 - 1), 0),
        flight_duration_limit_s=s.get("flight_duration_limit_s", optional(num(gt=0.0, le=3600.0)),
                                      None),
        ranges=ranges)
    s.close()
    return spec


__all__ = ["CampaignSpec", "Ranges", "draw_conditions", "load_campaign", "boolean"]

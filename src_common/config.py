"""Configuration loading with errors that name the file and the key.

Every tuning number lives in YAML under ``config/``. Loaders here turn a YAML
file into plain dataclasses and validate it; a malformed file raises
:class:`ConfigError` naming the file and the dotted key, and nothing is
half-applied.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import yaml

_REPO_CONFIG = Path(__file__).resolve().parent.parent / "config"


class ConfigError(ValueError):
    """A configuration file is malformed; the message names file and key."""

    def __init__(self, path: str | Path, key: str, problem: str):
        self.path = str(path)
        self.key = key
        self.problem = problem
        super().__init__(f"{self.path}: key '{key}': {problem}")

    def __reduce__(self):
        # picklable with its three arguments: a ConfigError raised in a worker
        # process (scenario matrices, campaigns) reaches the parent as itself
        return (type(self), (self.path, self.key, self.problem))


def config_dir() -> Path:
    """The ``config/`` folder (installed package data, or the repository checkout's)."""
    packaged = Path(str(resources.files("src_common") / "config"))
    if packaged.is_dir():  # the onboard wheel (deploy/build_onboard.py)
        return packaged
    # a checkout (editable install): its config/ beside pyproject.toml; a bare
    # site-packages/config of some other package is not ours
    if _REPO_CONFIG.is_dir() and (_REPO_CONFIG.parent / "pyproject.toml").is_file():
        return _REPO_CONFIG
    return packaged  # pragma: no cover


def resolve_config(name_or_path: str | Path, kind: str) -> Path:
    """Find a config by path, or by short name under ``config/<kind>/NAME.yaml``."""
    p = Path(name_or_path)
    if p.suffix in (".yaml", ".yml") and p.exists():
        return p
    cand = config_dir() / kind / f"{name_or_path}.yaml"
    if cand.exists():
        return cand
    if p.exists():
        return p
    raise ConfigError(name_or_path, "<file>", f"no such {kind} config (looked in {cand.parent})")


def load_yaml(path: str | Path) -> dict[str, Any]:
    """Read a YAML mapping; syntax errors name the file and line."""
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except OSError as exc:
        raise ConfigError(path, "<file>", f"cannot read: {exc.strerror}") from exc
    except UnicodeDecodeError as exc:
        raise ConfigError(path, "<file>", f"not a UTF-8 YAML file (byte {exc.start} is "
                          f"0x{exc.object[exc.start]:02x})") from exc
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f" at line {mark.line + 1}" if mark is not None else ""
        raise ConfigError(path, "<file>", f"YAML syntax error{where}: {exc}") from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, "<root>", "expected a mapping at top level")
    return data


class Section:
    """Typed access to a nested YAML mapping that reports full key paths."""

    def __init__(self, data: dict[str, Any], path: str | Path, prefix: str = ""):
        self.data = data
        self.path = path
        self.prefix = prefix

    def _key(self, key: str) -> str:
        return f"{self.prefix}.{key}" if self.prefix else key

    def only(self, allowed: tuple[str, ...]) -> None:
        """Refuse any key not in ``allowed`` (a typo must not pass silently)."""
        for k in self.data:
            if k not in allowed:
                raise ConfigError(self.path, self._key(str(k)),
                                  f"unknown key; expected one of {allowed}")

    def ordered(self, lo: str, hi: str, scale: float = 1.0, **kw: Any) -> tuple[float, float]:
        """Two floats ``lo < hi`` (each as :meth:`float` reads it, times ``scale``)."""
        a = self.float(lo, **kw) * scale
        b = self.float(hi, **kw) * scale
        if b <= a:
            raise ConfigError(self.path, self._key(hi), f"must be > {lo}")
        return a, b

    def has(self, key: str) -> bool:
        return key in self.data

    def section(self, key: str, required: bool = True) -> Section:
        if key not in self.data:
            if required:
                raise ConfigError(self.path, self._key(key), "missing section")
            return Section({}, self.path, self._key(key))
        val = self.data[key]
        if not isinstance(val, dict):
            raise ConfigError(self.path, self._key(key), "expected a mapping")
        return Section(val, self.path, self._key(key))

    def _get(self, key: str, default: Any) -> Any:
        if key in self.data:
            return self.data[key]
        if default is _REQUIRED:
            raise ConfigError(self.path, self._key(key), "missing")
        return default

    def float(self, key: str, default: Any = None, *, min: float | None = None,
              max: float | None = None, positive: bool = False) -> float:
        val = self._get(key, _REQUIRED if default is None else default)
        if isinstance(val, bool) or not isinstance(val, (int, float)):
            raise ConfigError(self.path, self._key(key), f"expected a number, got {val!r}")
        val = float(val)
        if not np.isfinite(val):
            raise ConfigError(self.path, self._key(key), "must be finite")
        if positive and val <= 0:
            raise ConfigError(self.path, self._key(key), f"must be > 0, got {val}")
        if min is not None and val < min:
            raise ConfigError(self.path, self._key(key), f"must be >= {min}, got {val}")
        if max is not None and val > max:
            raise ConfigError(self.path, self._key(key), f"must be <= {max}, got {val}")
        return val

    def int(self, key: str, default: Any = None, *, min: int | None = None) -> int:
        val = self._get(key, _REQUIRED if default is None else default)
        if isinstance(val, bool) or not isinstance(val, int):
            raise ConfigError(self.path, self._key(key), f"expected an integer, got {val!r}")
        if min is not None and val < min:
            raise ConfigError(self.path, self._key(key), f"must be >= {min}, got {val}")
        return val

    def bool(self, key: str, default: Any = None) -> bool:
        val = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(val, bool):
            raise ConfigError(self.path, self._key(key), f"expected true/false, got {val!r}")
        return val

    def str(self, key: str, default: Any = None, *, choices: tuple[str, ...] | None = None) -> str:
        val = self._get(key, _REQUIRED if default is None else default)
        if not isinstance(val, str):
            raise ConfigError(self.path, self._key(key), f"expected a string, got {val!r}")
        if choices is not None and val not in choices:
            raise ConfigError(self.path, self._key(key), f"must be one of {choices}, got {val!r}")
        return val

    def vector(self, key: str, n: int, default: Any = None) -> np.ndarray:
        val = self._get(key, _REQUIRED if default is None else default)
        try:
            arr = np.asarray(val, dtype=float)
        except (TypeError, ValueError) as exc:
            raise ConfigError(self.path, self._key(key), f"expected {n} numbers") from exc
        if arr.shape != (n,) or not np.all(np.isfinite(arr)):
            raise ConfigError(self.path, self._key(key),
                              f"expected {n} finite numbers, got {val!r}")
        return arr


_REQUIRED = object()


# --------------------------------------------------------------------------- airframe


@dataclass(frozen=True)
class ReferenceGeometry:
    area_m2: float
    span_m: float  # lateral reference length (BLREF): Cl, Cn and b/2V
    chord_m: float  # longitudinal reference length for c/2V
    pitch_moment_length_m: float  # length that dimensionalises CM (3.0 DATCOM, 1.5 thesis)
    moment_ref_station_m: np.ndarray  # DATCOM stations: x aft of nose, y right, z up


@dataclass(frozen=True)
class EngineConfig:
    max_static_thrust_N: float
    time_constant_s: float
    lapse_exponent: float  # T_max = T_SL * (rho/rho_SL)**n
    thrust_offset_z_m: float  # thrust line below the c.g. (+ down, body z)
    idle_throttle: float


@dataclass(frozen=True)
class ActuatorConfig:
    mode: str  # "realistic" or "instant"
    natural_frequency_rad_s: float
    damping: float
    rate_limit_rad_s: float
    rudder_limit_rad: float
    elevon_limit_rad: float
    flap_min_rad: float
    flap_max_rad: float


@dataclass(frozen=True)
class Airframe:
    name: str
    source: str
    mass_kg: float
    inertia_kgm2: np.ndarray  # 3x3 about the c.g., body axes
    cg_station_m: np.ndarray  # DATCOM stations: x aft of nose, y right, z up
    ref: ReferenceGeometry
    engine: EngineConfig
    actuators: ActuatorConfig
    latitude_deg: float
    aero_tables: str  # "default" = the tables shipped in sim/data
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def moment_arm_body_m(self) -> np.ndarray:
        """Vector from the c.g. to the aerodynamic moment reference, body axes."""
        d = self.ref.moment_ref_station_m - self.cg_station_m
        return np.array([-d[0], d[1], -d[2]])


def inertia_problem(inertia: np.ndarray) -> str | None:
    """Describe why an inertia tensor is not a physical rigid body, or None."""
    if not np.allclose(inertia, inertia.T, atol=1e-9):
        return "inertia tensor is not symmetric"
    w = np.linalg.eigvalsh(inertia)
    if np.any(w <= 0):
        return f"principal moments {np.round(w, 2).tolist()} are not all positive"
    a, b, c = np.sort(w)
    if a + b < c * (1 - 1e-9):
        return (
            f"principal moments {[round(a, 1), round(b, 1), round(c, 1)]} break the triangle "
            f"inequality ({a:.1f} + {b:.1f} < {c:.1f}): no mass distribution has them"
        )
    return None


def load_airframe(name_or_path: str | Path = "default") -> Airframe:
    """Load and validate an airframe config (``config/airframe/*.yaml``)."""
    path = resolve_config(name_or_path, "airframe")
    root = Section(load_yaml(path), path)
    inert = root.section("inertia_kgm2")
    ixx, iyy, izz = (inert.float(k, positive=True) for k in ("Ixx", "Iyy", "Izz"))
    ixz, ixy, iyz = (inert.float(k, 0.0) for k in ("Ixz", "Ixy", "Iyz"))
    # Off-diagonal keys are the tensor's own elements (J[0, 2] for Ixz), as
    # Appendix A prints its matrix, not the product-of-inertia integrals.
    J = np.array([[ixx, ixy, ixz], [ixy, iyy, iyz], [ixz, iyz, izz]])
    allow = root.bool("allow_unphysical_inertia", False)
    problem = inertia_problem(J)
    if problem and not allow:
        raise ConfigError(
            path, "inertia_kgm2",
            f"{problem}; set 'allow_unphysical_inertia: true' to use it anyway",
        )
    ref = root.section("reference")
    geo = ReferenceGeometry(
        area_m2=ref.float("area_m2", positive=True),
        span_m=ref.float("span_m", positive=True),
        chord_m=ref.float("chord_m", positive=True),
        pitch_moment_length_m=ref.float("pitch_moment_length_m", positive=True),
        moment_ref_station_m=ref.vector("moment_ref_station_m", 3),
    )
    eng = root.section("engine")
    engine = EngineConfig(
        max_static_thrust_N=eng.float("max_static_thrust_N", positive=True),
        time_constant_s=eng.float("time_constant_s", min=0.0),
        lapse_exponent=eng.float("lapse_exponent", min=0.0),
        thrust_offset_z_m=eng.float("thrust_offset_z_m"),
        idle_throttle=eng.float("idle_throttle", 0.0, min=0.0, max=1.0),
    )
    act = root.section("actuators")
    rad = np.pi / 180.0
    actuators = ActuatorConfig(
        mode=act.str("mode", choices=("realistic", "instant")),
        natural_frequency_rad_s=act.float("natural_frequency_rad_s", positive=True),
        damping=act.float("damping", positive=True),
        rate_limit_rad_s=act.float("rate_limit_deg_s", positive=True) * rad,
        rudder_limit_rad=act.float("rudder_limit_deg", positive=True) * rad,
        elevon_limit_rad=act.float("elevon_limit_deg", positive=True) * rad,
        flap_min_rad=act.float("flap_min_deg", 0.0) * rad,
        flap_max_rad=act.float("flap_max_deg", 40.0) * rad,
    )
    return Airframe(
        name=root.str("name"),
        source=str(path),
        mass_kg=root.float("mass_kg", positive=True),
        inertia_kgm2=J,
        cg_station_m=root.vector("cg_station_m", 3),
        ref=geo,
        engine=engine,
        actuators=actuators,
        latitude_deg=root.float("latitude_deg", 45.0, min=-90.0, max=90.0),
        aero_tables=root.str("aero_tables", "default"),
        extra={k: v for k, v in root.data.items() if k == "notes"},
    )

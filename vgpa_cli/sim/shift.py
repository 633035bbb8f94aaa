"""Domain shifts (issue 15): named distributions over the world, one draw per trial.

A shift is data: a TOML file, built in under `vgpa_cli/data/shifts/` (`fruit-size`,
`fruit-mass`, `stem`, `camera-pose`, `depth-noise`, `lighting`, `all`) or a user's own file
with the same keys. Every key is one parameter of the world, given as

    key = [lo, hi]                           # drawn uniformly in [lo, hi] each trial
    key = { range = [lo, hi], log = true }   # drawn log-uniformly (×0.5–2: ×½ and ×2 alike)
    key = 0.01                               # fixed

    description = "what it varies"           # optional, shown by `vgpa shifts list`
    include = ["stem", "lighting"]           # optional: other shifts (names or files, relative
                                             # to this one), merged first; own keys win

    [fruit]   radius_scale, mass_scale        every fruit's radius / mass × one factor
    [stem]    length_scale                    every peduncle's length × one factor
              damping_scale                   hinge damping × (the damping ratio ζ × it)
              buckle_scale                    buckle force ×
    [camera]  eye_offset                      m, per world axis (three draws)
              rotation_deg                    pan, tilt, roll about the camera's axes (three)
    [depth]   sigma                           m, std of metric Gaussian depth noise
              dropout                         share of pixels with no depth return
    [light]   direction_offset                per axis, × the nominal direction's length (three)
              color_scale                     per channel of the white light (three)

A key missing from a file keeps the world as it is (its neutral value). An unknown section
or key, a wrong type, lo > hi, or a value outside the key's allowed domain (`KEYS`: the world
must stay physical and the cluster in view) is a `ConfigError` naming the file and the key.

A factor is one number per trial for every fruit of the scene: the cluster keeps its layout
(a beneath obstacle stays beneath, the occlusion level keeps its meaning) and a trial's sample
is a handful of numbers a report can bin trials by.

Sampling: `Shift.sample(seed)` draws each key from its own stream,
`SeedSequence([seed, STREAM, crc32(key)])`: the trial's shift seed fixes the world, a key's
draw does not depend on which other keys the file has (`all` draws the `fruit-size` factor
`fruit-size` draws), and the env's `np_random` (start jitter, observer noise) is never
touched. `shifted_trial` turns a sample into what `World.load` takes for one trial.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
import zlib
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from vgpa_cli.config import CameraConfig, FruitConfig, WorldConfig
from vgpa_cli.errors import ConfigError
from vgpa_cli.scenarios.generator import GeneratorConfig
from vgpa_cli.scenarios.model import FruitSpec, GripperStart, Scenario
from vgpa_cli.sim.camera import CameraShift

STREAM = 0x5348_4946  # "SHIF": the shift's streams, apart from everything else a seed feeds
NO_SHIFT = "none"
BUILT_IN = ("fruit-size", "fruit-mass", "stem", "camera-pose", "depth-noise", "lighting", "all")


@dataclass(frozen=True)
class Key:
    neutral: float
    """The value that leaves the world as it is."""
    domain: tuple[float, float]
    """Allowed values (inclusive)."""
    dims: int = 1
    """How many values a trial draws (three: one per axis or channel)."""
    unit: str = "×"


KEYS: dict[str, dict[str, Key]] = {
    "fruit": {"radius_scale": Key(1.0, (0.5, 1.5)),
              "mass_scale": Key(1.0, (0.2, 5.0))},
    "stem": {"length_scale": Key(1.0, (0.5, 1.5)),
             "damping_scale": Key(1.0, (0.05, 20.0)),
             "buckle_scale": Key(1.0, (0.05, 20.0))},
    "camera": {"eye_offset": Key(0.0, (-0.05, 0.05), 3, "m"),
               "rotation_deg": Key(0.0, (-10.0, 10.0), 3, "deg")},
    "depth": {"sigma": Key(0.0, (0.0, 0.01), 1, "m"),
              "dropout": Key(0.0, (0.0, 0.5), 1, "share")},
    "light": {"direction_offset": Key(0.0, (-1.0, 1.0), 3, "× |direction|"),
              "color_scale": Key(1.0, (0.0, 2.0), 3)},
}
TOP_LEVEL = ("description", "include")
SAMPLE_FIELD = {
    "fruit.radius_scale": "radius_scale", "fruit.mass_scale": "mass_scale",
    "stem.length_scale": "length_scale", "stem.damping_scale": "damping_scale",
    "stem.buckle_scale": "buckle_scale", "camera.eye_offset": "eye_offset",
    "camera.rotation_deg": "rotation_deg", "depth.sigma": "depth_sigma",
    "depth.dropout": "depth_dropout", "light.direction_offset": "light_direction",
    "light.color_scale": "light_color",
}
"""Which `ShiftSample` field a key's draw lands in (the light's direction resolved)."""


@dataclass(frozen=True)
class Range:
    lo: float
    hi: float
    log: bool = False

    def draw(self, rng: np.random.Generator, n: int) -> np.ndarray:
        if self.lo == self.hi:
            return np.full(n, self.lo)
        if self.log:
            return np.exp(rng.uniform(math.log(self.lo), math.log(self.hi), n))
        return rng.uniform(self.lo, self.hi, n)

    def text(self) -> str:
        if self.lo == self.hi:
            return f"{self.lo:g}"
        return f"[{self.lo:g}, {self.hi:g}]" + (" log-uniform" if self.log else "")


@dataclass(frozen=True)
class ShiftSample:
    """One trial's draw of a shift: plain numbers, JSON-able (`to_dict`), neutral where the
    shift does not vary a parameter."""

    name: str
    seed: int
    """The trial's shift seed (the env's reset seed)."""
    radius_scale: float = 1.0
    mass_scale: float = 1.0
    length_scale: float = 1.0
    damping_scale: float = 1.0
    buckle_scale: float = 1.0
    eye_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """m, world axes."""
    rotation_deg: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """Pan, tilt, roll (deg)."""
    depth_sigma: float = 0.0
    """m."""
    depth_dropout: float = 0.0
    light_direction: tuple[float, float, float] = CameraConfig().light_direction
    light_color: tuple[float, float, float] = (1.0, 1.0, 1.0)

    def to_dict(self) -> dict[str, Any]:
        return {k: (list(v) if isinstance(v, tuple) else v)
                for k, v in dataclasses.asdict(self).items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> ShiftSample:
        return cls(**{k: (tuple(v) if isinstance(v, list) else v) for k, v in d.items()})


@dataclass(frozen=True)
class Shift:
    """A validated shift: a range per key it varies."""

    name: str
    ranges: dict[str, Range] = field(default_factory=dict)
    """`section.key` → its range."""
    description: str = ""
    source: str = ""
    """The file it was read from."""

    def sample(self, seed: int, camera: CameraConfig | None = None) -> ShiftSample:
        """This shift's draw for the trial whose shift seed is `seed` (≥ 0)."""
        if seed < 0:
            raise ConfigError(f"a shift seed must be ≥ 0, not {seed}")
        cam = camera or CameraConfig()
        v: dict[str, np.ndarray] = {}
        for section, keys in KEYS.items():
            for key, spec in keys.items():
                name = f"{section}.{key}"
                r = self.ranges.get(name)
                v[name] = (np.full(spec.dims, spec.neutral) if r is None else
                           r.draw(np.random.default_rng(_stream_seed(seed, name)), spec.dims))
        nominal = np.asarray(cam.light_direction, dtype=float)
        direction = nominal + v["light.direction_offset"] * float(np.linalg.norm(nominal))
        return ShiftSample(
            name=self.name, seed=int(seed),
            radius_scale=_one(v["fruit.radius_scale"]), mass_scale=_one(v["fruit.mass_scale"]),
            length_scale=_one(v["stem.length_scale"]),
            damping_scale=_one(v["stem.damping_scale"]),
            buckle_scale=_one(v["stem.buckle_scale"]),
            eye_offset=_three(v["camera.eye_offset"]),
            rotation_deg=_three(v["camera.rotation_deg"]),
            depth_sigma=_one(v["depth.sigma"]), depth_dropout=_one(v["depth.dropout"]),
            light_direction=_three(direction),
            light_color=_three(v["light.color_scale"]),
        )

    def summary(self) -> str:
        """One line: what it varies."""
        parts = [f"{k} {r.text()}" for k, r in self.ranges.items()]
        return "; ".join(parts) if parts else "nothing"


def _stream_seed(seed: int, name: str) -> np.random.SeedSequence:
    return np.random.SeedSequence([int(seed), STREAM, zlib.crc32(name.encode())])


def _one(a: np.ndarray) -> float:
    return float(a[0])


def _three(a: np.ndarray) -> tuple[float, float, float]:
    return (float(a[0]), float(a[1]), float(a[2]))


# ---------------------------------------------------------------------------- loading
def load_shift(spec: Shift | str | Path | None) -> Shift | None:
    """A shift by built-in name or TOML file; None or `none` is no shift."""
    if spec is None or isinstance(spec, Shift):
        return spec
    if str(spec) == NO_SHIFT:
        return None
    return _load(spec, frozenset())


def _load(spec: str | Path, seen: frozenset[str], base: Path | None = None) -> Shift:
    text, where, name, home = _read(spec, base)
    key = where if home is None else str(home / Path(where).name)  # one file, however named
    if key in seen:
        raise ConfigError(f"shift file {where}: includes itself")
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise ConfigError(f"shift file {where}: not valid TOML ({e})") from None
    return _parse(data, name, where, home, seen | {key})


def _read(spec: str | Path, base: Path | None) -> tuple[str, str, str, Path | None]:
    """(text, where it came from, shift name, the folder its includes are relative to; None
    for a built-in, whose includes are built-in names) of a built-in name or a file."""
    s = str(spec)
    if s in BUILT_IN:
        ref = resources.files("vgpa_cli") / "data" / "shifts" / f"{s}.toml"
        return ref.read_text(), f"{s}.toml (built in)", s, None
    p = Path(spec)
    if base is not None and not p.is_absolute():
        p = base / p
    if not p.is_file():
        raise ConfigError(f"unknown shift '{s}': not a built-in ({', '.join(BUILT_IN)}) "
                          f"and no such file")
    try:
        return p.read_text(), str(p), p.stem, p.resolve().parent
    except (OSError, UnicodeDecodeError) as e:
        raise ConfigError(f"shift file {p}: cannot be read ({e})") from None


def _parse(data: dict[str, Any], name: str, path: str, home: Path | None,
           seen: frozenset[str]) -> Shift:
    ranges: dict[str, Range] = {}
    desc = data.get("description", "")
    if not isinstance(desc, str):
        raise ConfigError(f"shift file {path}: 'description' must be a string")
    include = data.get("include", [])
    if not isinstance(include, list) or not all(isinstance(i, str) for i in include):
        raise ConfigError(f"shift file {path}: 'include' must be a list of shift names or files")
    for inc in include:
        ranges.update(_load(inc, seen, home).ranges)
    for section, body in data.items():
        if section in TOP_LEVEL:
            continue
        if section not in KEYS:
            raise ConfigError(f"shift file {path}: unknown key '{section}' (known: "
                              f"{', '.join((*TOP_LEVEL, *KEYS))})")
        if not isinstance(body, dict):
            raise ConfigError(f"shift file {path}: '{section}' must be a table ([{section}])")
        for key, value in body.items():
            where = f"{section}.{key}"
            if key not in KEYS[section]:
                raise ConfigError(f"shift file {path}: unknown key '{where}' (known: "
                                  f"{', '.join(KEYS[section])})")
            ranges[where] = _range(value, KEYS[section][key], path, where)
    return Shift(name=name, ranges=ranges, description=desc, source=path)


def _range(value: Any, spec: Key, path: str, where: str) -> Range:
    def bad(why: str) -> ConfigError:
        return ConfigError(f"shift file {path}: '{where}' {why}")

    log = False
    if isinstance(value, dict):
        unknown = set(value) - {"range", "log"}
        if unknown or "range" not in value:
            raise bad("as a table takes `range = [lo, hi]` and optionally `log = true`")
        log = value.get("log", False)
        if not isinstance(log, bool):
            raise bad(f"'log' must be true or false, got {log!r}")
        value = value["range"]
    if _is_number(value):
        lo = hi = float(value)
    elif isinstance(value, list) and len(value) == 2 and all(_is_number(v) for v in value):
        lo, hi = float(value[0]), float(value[1])
    else:
        raise bad(f"must be a number or [lo, hi], got {value!r}")
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise bad("must be finite")
    if lo > hi:
        raise bad(f"has lo > hi ({lo:g} > {hi:g})")
    dlo, dhi = spec.domain
    if lo < dlo or hi > dhi:
        raise bad(f"must lie within [{dlo:g}, {dhi:g}] ({spec.unit}), got {Range(lo, hi).text()}")
    if log and lo <= 0:
        raise bad("log-uniform needs lo > 0")
    return Range(lo, hi, log)


def _is_number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def built_in_shifts() -> list[Shift]:
    return [s for s in (load_shift(n) for n in BUILT_IN) if s is not None]


# ---------------------------------------------------------------------------- applying
@dataclass(frozen=True)
class ShiftedTrial:
    """What `World.load` takes for one shifted trial."""

    scenario: Scenario
    fruit: FruitConfig
    camera: CameraShift | None


def shifted_trial(sample: ShiftSample, scenario: Scenario, cfg: WorldConfig
                  ) -> ShiftedTrial:
    """The trial's world under `sample`: fruit resized, reweighted and rehung
    (`shifted_scenario`), the peduncles' damping and buckle force scaled, the camera shifted."""
    fruit = dataclasses.replace(cfg.fruit,
                                damping_ratio=cfg.fruit.damping_ratio * sample.damping_scale,
                                buckle_force=cfg.fruit.buckle_force * sample.buckle_scale)
    return ShiftedTrial(shifted_scenario(scenario, sample), fruit,
                        camera_shift(sample, cfg.camera))


def camera_shift(sample: ShiftSample, cfg: CameraConfig) -> CameraShift | None:
    """The sensor part of the sample, or None when it leaves the camera as it is (so an
    unshifted camera renders by the very same path as without a shift)."""
    neutral = (not any(sample.eye_offset) and not any(sample.rotation_deg)
               and sample.depth_sigma == 0 and sample.depth_dropout == 0
               and sample.light_color == (1.0, 1.0, 1.0)
               and tuple(sample.light_direction) == tuple(cfg.light_direction))
    if neutral:
        return None
    return CameraShift(eye_offset=sample.eye_offset, rotation_deg=sample.rotation_deg,
                       light_direction=sample.light_direction, light_color=sample.light_color,
                       depth_sigma=sample.depth_sigma, depth_dropout=sample.depth_dropout,
                       noise_seed=int(_stream_seed(sample.seed, "depth.noise")
                                      .generate_state(1)[0]))


MIN_GAP = GeneratorConfig().min_gap
"""Fruit start at least this far apart, surface to surface (m), as the generator places them."""
MIN_STEM_ABOVE = 0.005
"""A fruit moved up keeps its top at least this far below its attach point (m)."""


def shifted_scenario(scenario: Scenario, sample: ShiftSample) -> Scenario:
    """The scene with every radius, mass and peduncle length scaled by the sample's factors.

    Scaled fruit may start inside each other (the generator leaves gaps of 1 mm). The target
    hangs where the factors put it; each obstacle, nearest the target first, that comes
    closer than `MIN_GAP` to a fruit already placed is moved away from that fruit along their
    line of centres, just far enough (as the bigger fruit would push it), its attach point
    moving along the gutter with it and its stem taking up the rest. Only clashing obstacles
    move, by a few mm, so the cluster keeps its layout. The cup's start keeps its clearance
    below the lowest fruit."""
    if (sample.radius_scale, sample.mass_scale, sample.length_scale) == (1.0, 1.0, 1.0):
        return scenario

    def scaled(f: FruitSpec) -> FruitSpec:
        return dataclasses.replace(f, diameter=f.diameter * sample.radius_scale,
                                   mass=f.mass * sample.mass_scale,
                                   peduncle_length=f.peduncle_length * sample.length_scale)

    target = scaled(scenario.target)
    obstacles = [scaled(o) for o in scenario.obstacles]
    placed = [target]
    t0 = np.asarray(target.rest_position)
    order = sorted(range(len(obstacles)), key=lambda i: float(
        np.linalg.norm(np.asarray(obstacles[i].rest_position) - t0)))
    for i in order:
        obstacles[i] = _clear(obstacles[i], placed)
        placed.append(obstacles[i])
    gs = scenario.gripper_start
    drop = _lowest(scenario.fruits) - _lowest((target, *obstacles))
    start = GripperStart((gs.position[0], gs.position[1], gs.position[2] - drop), gs.roll,
                         gs.pitch)
    return dataclasses.replace(scenario, target=target, obstacles=tuple(obstacles),
                               gripper_start=start)


def _lowest(fruits) -> float:
    return min(f.rest_position[2] - f.radius for f in fruits)


def _clear(fruit: FruitSpec, placed: list[FruitSpec]) -> FruitSpec:
    """`fruit` moved until it is `MIN_GAP` clear of every fruit in `placed`: away from each
    fruit it clashes with along their line of centres; in a pocket no such step clears,
    straight down below them all."""
    c = np.asarray(fruit.rest_position, dtype=float)
    for _ in range(8 * len(placed)):
        clash = next((p for p in placed if _gap(fruit.radius, c, p) < MIN_GAP), None)
        if clash is None:
            return _hung_at(fruit, c)
        p = np.asarray(clash.rest_position)
        away = c - p
        n = float(np.linalg.norm(away))
        away = away / n if n > 1e-9 else np.array([0.0, 0.0, -1.0])
        c = p + away * (fruit.radius + clash.radius + MIN_GAP * 1.001)
    c[2] = min(p[2] for p in (np.asarray(q.rest_position) for q in placed))
    c[2] -= fruit.radius + max(q.radius for q in placed) + MIN_GAP * 1.001
    return _hung_at(fruit, c)


def _hung_at(fruit: FruitSpec, centre: np.ndarray) -> FruitSpec:
    """`fruit` resting at `centre`: its attach point straight above at the same height."""
    z = fruit.attach[2]
    length = max(z - float(centre[2]), fruit.radius + MIN_STEM_ABOVE)
    return dataclasses.replace(fruit, attach=(float(centre[0]), float(centre[1]), z),
                               peduncle_length=length)


def _gap(radius: float, centre: np.ndarray, other: FruitSpec) -> float:
    return (float(np.linalg.norm(centre - np.asarray(other.rest_position)))
            - radius - other.radius)

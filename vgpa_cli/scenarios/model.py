"""The scenario: one strawberry cluster and where the gripper starts.

A scenario is plain data (JSON on disk, validated by `schema.py`). The world is built from it
and nothing else, so two methods given the same scenario start from the same world.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Literal

Level = Literal["slight", "moderate", "dense"]
LEVELS: tuple[Level, ...] = ("slight", "moderate", "dense")
Mount = Literal["peduncle", "stand"]
MOUNTS: tuple[Mount, ...] = ("peduncle", "stand")
"""What holds a fruit up (`FruitSpec.mount`); the first is the default."""
SCHEMA_VERSION = 1


@dataclass(frozen=True)
class FruitSpec:
    """One fruit hanging from an attach point under the gutter, on its peduncle (or, on the
    ladder's first rung, on a stand: `mount`)."""

    attach: tuple[float, float, float]
    """Where the peduncle meets the gutter (m, world frame)."""
    peduncle_length: float
    """From the attach point to the fruit centre (m)."""
    diameter: float
    """Fruit diameter (m)."""
    mass: float
    """Fruit mass (kg)."""
    color: tuple[float, float, float] = (0.82, 0.08, 0.10)
    """RGB in [0, 1]: red for ripe, green or white for unripe."""
    placement: str = "target"
    """How the generator placed it: `target`, `beneath`, `side` or `behind`."""
    mount: str = "peduncle"
    """What holds it where it hangs (`MOUNTS`): `peduncle`, a compliant stem (pushed aside,
    the fruit swings back under gravity), or `stand`, a support that yields to the cup and
    keeps the pose it was pushed to (`vgpa_cli.sim.fruit`). Written to a file only when it
    is not `peduncle`, so every file and content hash of a peduncle fruit is what it was."""

    @property
    def radius(self) -> float:
        return self.diameter / 2.0

    @property
    def rest_position(self) -> tuple[float, float, float]:
        """Where the fruit centre hangs at rest: straight below the attach point."""
        x, y, z = self.attach
        return (x, y, z - self.peduncle_length)

    def to_json(self) -> dict[str, Any]:
        return {
            "attach": [round(v, 6) for v in self.attach],
            "peduncle_length": round(self.peduncle_length, 6),
            "diameter": round(self.diameter, 6),
            "mass": round(self.mass, 6),
            "color": [round(v, 4) for v in self.color],
            "placement": self.placement,
            **({} if self.mount == MOUNTS[0] else {"mount": self.mount}),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> FruitSpec:
        return cls(
            attach=tuple(float(v) for v in d["attach"]),  # type: ignore[arg-type]
            peduncle_length=float(d["peduncle_length"]),
            diameter=float(d["diameter"]),
            mass=float(d["mass"]),
            color=tuple(float(v) for v in d.get("color", (0.82, 0.08, 0.10))),  # type: ignore[arg-type]
            placement=str(d.get("placement", "target")),
            mount=str(d.get("mount", MOUNTS[0])),
        )


@dataclass(frozen=True)
class GripperStart:
    position: tuple[float, float, float]
    """End-effector (cavity centre) position at the start of a trial (m)."""
    roll: float = 0.0
    """Initial roll (rad)."""
    pitch: float = 0.0
    """Initial pitch (rad)."""

    def to_json(self) -> dict[str, Any]:
        return {
            "position": [round(v, 6) for v in self.position],
            "roll": round(self.roll, 6),
            "pitch": round(self.pitch, 6),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> GripperStart:
        return cls(
            position=tuple(float(v) for v in d["position"]),  # type: ignore[arg-type]
            roll=float(d.get("roll", 0.0)),
            pitch=float(d.get("pitch", 0.0)),
        )


@dataclass(frozen=True)
class Scenario:
    id: str
    level: Level
    target: FruitSpec
    obstacles: tuple[FruitSpec, ...]
    gripper_start: GripperStart
    seed: int
    suite: str = ""
    extra: dict[str, Any] = field(default_factory=dict, compare=False)
    certificate: dict[str, Any] | None = field(default=None, compare=False)
    """The oracle's certificate (`vgpa scenarios certify`): `{"oracle": version, "trials":
    [{"trial", "solved", "plan", "rollouts"}, …]}`; None if not certified. Not part of the
    scene: a certified file holds the same world as before."""

    @property
    def fruits(self) -> tuple[FruitSpec, ...]:
        """Target first, then the obstacles in file order."""
        return (self.target, *self.obstacles)

    def to_json(self) -> dict[str, Any]:
        doc = {
            "schema_version": SCHEMA_VERSION,
            "id": self.id,
            "level": self.level,
            "suite": self.suite,
            "seed": self.seed,
            "target": self.target.to_json(),
            "obstacles": [o.to_json() for o in self.obstacles],
            "gripper_start": self.gripper_start.to_json(),
        }
        if self.certificate is not None:
            doc["certificate"] = self.certificate
        return doc

    @classmethod
    def from_json(cls, d: dict[str, Any]) -> Scenario:
        return cls(
            id=str(d["id"]),
            level=d["level"],
            target=FruitSpec.from_json(d["target"]),
            obstacles=tuple(FruitSpec.from_json(o) for o in d["obstacles"]),
            gripper_start=GripperStart.from_json(d["gripper_start"]),
            seed=int(d["seed"]),
            suite=str(d.get("suite", "")),
            certificate=d.get("certificate"),
        )

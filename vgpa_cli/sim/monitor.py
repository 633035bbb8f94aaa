"""What a trial has felt: the peak contact force the cup put on each fruit and the peak pull
on each peduncle, watched every physics step (docs/design.md §2: damage is a 10 N peak, a torn
stem a 6 N one, and a 24 Hz sample would miss either).

This runs up to ten times per control step, so the queries are bound once per loaded world
(`Watch`) and the loop works on the raw tuples PyBullet returns: every NumPy conversion or
extra Python call here is paid 10–50 times a step.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field

from vgpa_cli.sim.fruit import STEM_LINK

NEAR_MARGIN = 0.05
"""Grow the cup's bounding box by this much when asking whether it may touch a fruit (m)."""


@dataclass
class Monitor:
    """What a trial has felt so far (body uid → newtons)."""

    max_contact: dict[int, float] = field(default_factory=dict)
    max_tension: dict[int, float] = field(default_factory=dict)
    nan: bool = False

    def copy(self) -> Monitor:
        return Monitor(dict(self.max_contact), dict(self.max_tension), self.nan)


class Watch:
    """The contact and stem queries of one loaded world, bound once."""

    def __init__(self, client, cup_uid: int, fruit_uids: list[int]) -> None:
        self._aabb = functools.partial(client.getAABB, cup_uid)
        self._overlapping = client.getOverlappingObjects
        self._contacts = functools.partial(client.getContactPoints, bodyA=cup_uid)
        self._joint_state = client.getJointState
        self._fruit_uids = list(fruit_uids)
        self._fruit_set = frozenset(fruit_uids)

    def near(self) -> bool:
        """Can the cup touch a fruit during the next control step? One broadphase query on
        the cup's bounding box grown by `NEAR_MARGIN` (the cup moves ≤ 10 mm a step and a
        swinging fruit ≤ ~20 mm), so steps far from every fruit skip the per-sub-step contact
        watch. The margin is generous: a miss would only hide a contact that cannot happen."""
        lo, hi = self._aabb()
        m = NEAR_MARGIN
        hits = self._overlapping([lo[0] - m, lo[1] - m, lo[2] - m],
                                 [hi[0] + m, hi[1] + m, hi[2] + m])
        if not hits:
            return False
        fruit = self._fruit_set
        return any(uid in fruit for uid, _ in hits)

    def physics_step(self, m: Monitor) -> set[int] | None:
        """After one physics step: the contact force on every fruit the cup touches, and the
        stem tension of those fruit. Returns the fruit read (None if none).

        Only the cup can load a stem toward its 6 N limit (a hanging 25 g fruit swinging at
        0.5 m/s pulls m·g + m·v²/L < 0.4 N), so a stem is read in every physics step while the
        cup touches its fruit; the other stems (a fruit pushed by a pushed neighbour) are read
        once per control step in `stems`."""
        fruit = self._fruit_set
        contact = m.max_contact
        touched = None
        for cp in self._contacts():
            uid = cp[2]
            if uid in fruit:
                force = cp[9]
                if not math.isfinite(force):
                    m.nan = True
                    continue
                if force > contact.get(uid, 0.0):
                    contact[uid] = force
                if touched is None:
                    touched = {uid}
                else:
                    touched.add(uid)
        if touched:
            for uid in touched:
                self._record_tension(m, uid)
        return touched

    def stems(self, m: Monitor, read: set[int] | None = None) -> None:
        """Every stem's tension, at the end of a watched control step. The stems in `read`
        were read in this same physics state (the last sub-step's watch): reading them again
        would return the same numbers, so they are skipped."""
        for uid in self._fruit_uids:
            if read is None or uid not in read:
                self._record_tension(m, uid)

    def _record_tension(self, m: Monitor, uid: int) -> None:
        # Pull along the peduncle (N), what would snap it: the second hinge reports its
        # reaction in the fruit link's frame, whose z runs up the stem (at rest it reads
        # +m·g). Compression is not counted: a real stem buckles under it, and a squeezed
        # fruit shows up as contact force instead.
        t = self._joint_state(uid, STEM_LINK)[2][2]
        if not math.isfinite(t):
            m.nan = True
        elif t > m.max_tension.get(uid, 0.0):
            m.max_tension[uid] = t

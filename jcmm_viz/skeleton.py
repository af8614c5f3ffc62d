"""The joint tree: names, parents, a top-down order, and bone lengths."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Skeleton"]


@dataclass(frozen=True)
class Skeleton:
    """A tree (or forest) of joints.

    ``parents[i]`` is the index of joint i's parent, or -1 for a root. ``order`` lists every
    joint after its parent (top-down), which is the order the joint-chain filter visits them.
    """

    joints: tuple[str, ...]
    parents: tuple[int, ...]
    order: tuple[int, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if len(self.joints) != len(self.parents):
            raise ValueError("joints and parents differ in length")
        if len(self.joints) == 0:
            raise ValueError("there must be at least one joint")
        if len(set(self.joints)) != len(self.joints):
            raise ValueError("joint names must be unique")
        for i, p in enumerate(self.parents):
            if not (p == -1 or 0 <= p < len(self.joints)) or p == i:
                raise ValueError(f"joint {self.joints[i]!r} has an invalid parent")
        object.__setattr__(self, "order", self._top_down())

    @classmethod
    def from_names(cls, joints: Sequence[str], parents: Sequence[str | None]) -> Skeleton:
        """Build from joint names and parent names (None for a root).

        Raises ValueError naming the offending joint for an unknown parent or a cycle.
        """
        joints = tuple(joints)
        index = {name: i for i, name in enumerate(joints)}
        if len(index) != len(joints):
            raise ValueError("joint names must be unique")
        if len(parents) != len(joints):
            raise ValueError(f"{len(joints)} joints but {len(parents)} parents")
        ids = []
        for name, parent in zip(joints, parents, strict=True):
            if parent is None:
                ids.append(-1)
            elif parent not in index:
                raise ValueError(f"joint {name!r} has unknown parent {parent!r}")
            elif parent == name:
                raise ValueError(f"joint {name!r} is its own parent")
            else:
                ids.append(index[parent])
        return cls(joints, tuple(ids))

    def _top_down(self) -> tuple[int, ...]:
        depth = [-1] * len(self.joints)
        for start in range(len(self.joints)):
            path = []
            j = start
            while j != -1 and depth[j] == -1:
                if j in path:
                    cycle = " -> ".join(self.joints[k] for k in path[path.index(j) :] + [j])
                    raise ValueError(f"the parents form a cycle: {cycle}")
                path.append(j)
                j = self.parents[j]
            base = -1 if j == -1 else depth[j]
            for k in reversed(path):
                base += 1
                depth[k] = base
        order = sorted(range(len(self.joints)), key=lambda k: (depth[k], k))
        return tuple(order)

    @property
    def roots(self) -> tuple[int, ...]:
        return tuple(i for i, p in enumerate(self.parents) if p == -1)

    @property
    def bones(self) -> tuple[tuple[int, int], ...]:
        """``(parent, child)`` index pairs in top-down order."""
        return tuple((self.parents[j], j) for j in self.order if self.parents[j] != -1)

    def children(self, joint: int) -> tuple[int, ...]:
        return tuple(j for j, p in enumerate(self.parents) if p == joint)

    def index(self, name: str) -> int:
        return self.joints.index(name)

    def bone_lengths(self, positions: np.ndarray) -> np.ndarray:
        """``(K, 3)`` positions -> ``(K,)`` distance of each joint to its parent (NaN at roots)."""
        positions = np.asarray(positions, dtype=np.float64)
        lengths = np.full(len(self.joints), np.nan)
        for p, c in self.bones:
            lengths[c] = np.linalg.norm(positions[c] - positions[p])
        return lengths

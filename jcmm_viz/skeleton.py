"""The joint tree: names, parents, a top-down order, bone lengths, and what makes a tree valid.

Every rule about joints and parents lives here (names non-empty, unique and without '/', one parent per
joint, parents that exist, no joint its own parent, a root, no cycle), and so does the rule
about bones (:data:`MIN_BONE_MM`). A ValueError's message starts with the offending
parameter (``joints[2] ...``, ``parents[1] (elbow) ...``), so a reader whose file uses the
same names can report it as it stands.
"""

from __future__ import annotations

import difflib
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Skeleton", "MIN_BONE_MM"]

#: A bone shorter than this (in mm) is degenerate: its direction is undefined.
MIN_BONE_MM = 1.0


def _check_names(joints: tuple) -> None:
    if not joints:
        raise ValueError("joints is empty: there must be at least one joint")
    seen: dict[str, int] = {}
    for i, name in enumerate(joints):
        if not isinstance(name, str) or not name.strip():
            raise ValueError(f"joints[{i}] must be a non-empty string (a joint name), got {name!r}")
        if "/" in name:
            raise ValueError(
                f"joints[{i}] {name!r} contains '/', which separates the parts of a recording's "
                f"entity paths (world/particles/<joint>); use another character, e.g. '_'"
            )
        if name != name.strip():
            raise ValueError(
                f"joints[{i}] {name!r} begins or ends with white space, which a recording's "
                f"entity path cannot hold at its end; remove it"
            )
        if name in seen:
            raise ValueError(
                f"joints[{i}] {name!r} repeats joints[{seen[name]}]; joint names must be unique"
            )
        seen[name] = i


def _check_count(joints: tuple, parents: Sequence) -> None:
    if len(parents) != len(joints):
        raise ValueError(
            f"parents has {len(parents)} entries but joints has {len(joints)}; give one "
            f"parent (or null/None for a root) per joint, in the same order"
        )


@dataclass(frozen=True)
class Skeleton:
    """A tree (or forest) of joints.

    ``parents[i]`` is the index of joint i's parent, or -1 for a root. ``order`` lists every
    joint after its parent (top-down), which is the order the joint-chain filter visits them.
    Raises ValueError for anything that is not such a tree.
    """

    joints: tuple[str, ...]
    parents: tuple[int, ...]
    order: tuple[int, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        _check_names(tuple(self.joints))
        _check_count(tuple(self.joints), self.parents)
        for i, p in enumerate(self.parents):
            where = f"parents[{i}] ({self.joints[i]})"
            if p == i:
                raise ValueError(f"{where} is its own parent")
            is_index = isinstance(p, (int, np.integer)) and not isinstance(p, bool)
            if not (is_index and -1 <= p < len(self.joints)):
                raise ValueError(
                    f"{where} has an invalid parent {p!r}: a joint index, or -1 for a root"
                )
        if -1 not in self.parents:
            raise ValueError(
                "parents has no root: every joint has a parent, but at least one (a root) must "
                "have none"
            )
        object.__setattr__(self, "order", self._top_down())

    @classmethod
    def from_names(cls, joints: Sequence[str], parents: Sequence[str | None]) -> Skeleton:
        """Build from joint names and parent names (None for a root).

        Raises ValueError naming the offending joint for an unknown parent or a cycle.
        """
        joints = tuple(joints)
        _check_names(joints)
        _check_count(joints, parents)
        index = {name: i for i, name in enumerate(joints)}
        ids = []
        for i, parent in enumerate(parents):
            where = f"parents[{i}] ({joints[i]})"
            if parent is None:
                ids.append(-1)
            elif not isinstance(parent, str):
                raise ValueError(
                    f"{where} must be a joint name, or null/None for a root, got {parent!r}"
                )
            elif parent not in index:
                close = difflib.get_close_matches(parent, joints, n=1, cutoff=0.75)
                hint = f" (did you mean {close[0]!r}?)" if close else ""
                raise ValueError(
                    f"{where} names unknown parent {parent!r}, not one of joints{hint}"
                )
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
                    raise ValueError(
                        f"parents form a cycle: {cycle} (every chain of parents must end at a "
                        f"root, a joint without a parent)"
                    )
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

    def check_bones(self, positions: np.ndarray) -> np.ndarray:
        """:meth:`bone_lengths` of ``positions``, or ValueError naming the first bone (top
        down) shorter than :data:`MIN_BONE_MM`. A bone with an unknown (NaN) end is not
        checked."""
        lengths = self.bone_lengths(positions)
        for parent, child in self.bones:
            if lengths[child] < MIN_BONE_MM:
                raise ValueError(
                    f"bone {self.joints[parent]} -> {self.joints[child]} is "
                    f"{lengths[child]:.3g} mm long; a bone must be at least {MIN_BONE_MM:g} mm "
                    f"(a shorter one has no direction)"
                )
        return lengths

"""Unit tests of jcmm_viz.skeleton.Skeleton: top-down order, tree queries, validation."""

from __future__ import annotations

import numpy as np
import pytest

from jcmm_viz.skeleton import Skeleton


def assert_top_down(skeleton: Skeleton) -> None:
    """Every joint appears exactly once, after its parent."""
    order = skeleton.order
    assert sorted(order) == list(range(len(skeleton.joints)))
    position = {j: k for k, j in enumerate(order)}
    for j, p in enumerate(skeleton.parents):
        if p != -1:
            assert position[p] < position[j], (skeleton.joints[p], skeleton.joints[j])


def test_chain_in_listed_order() -> None:
    sk = Skeleton.from_names(
        ["right_shoulder", "right_elbow", "right_wrist"], [None, "right_shoulder", "right_elbow"]
    )
    assert sk.parents == (-1, 0, 1)
    assert sk.order == (0, 1, 2)
    assert sk.roots == (0,)
    assert sk.bones == ((0, 1), (1, 2))
    assert sk.children(0) == (1,) and sk.children(1) == (2,) and sk.children(2) == ()
    assert sk.index("right_wrist") == 2


def test_chain_listed_bottom_up_is_ordered_top_down() -> None:
    sk = Skeleton.from_names(["wrist", "elbow", "shoulder"], ["elbow", "shoulder", None])
    assert sk.parents == (1, 2, -1)
    assert sk.order == (2, 1, 0)
    assert sk.roots == (2,)
    assert sk.bones == ((2, 1), (1, 0))
    assert_top_down(sk)


TWO_ARMS = ["left_elbow", "shoulder_centre", "right_shoulder", "right_elbow", "left_shoulder"]
TWO_ARM_PARENTS = ["left_shoulder", None, "shoulder_centre", "right_shoulder", "shoulder_centre"]


def test_two_arm_tree() -> None:
    sk = Skeleton.from_names(TWO_ARMS, TWO_ARM_PARENTS)
    assert sk.parents == (4, -1, 1, 2, 1)
    assert_top_down(sk)
    # Depth first, then index: centre; both shoulders; both elbows.
    assert sk.order == (1, 2, 4, 0, 3)
    assert sk.roots == (1,)
    assert sk.bones == ((1, 2), (1, 4), (4, 0), (2, 3))
    assert sk.children(1) == (2, 4)
    assert sk.children(4) == (0,)
    assert sk.children(2) == (3,)
    assert sk.children(0) == () and sk.children(3) == ()


def test_forest_has_several_roots() -> None:
    sk = Skeleton.from_names(["a", "b", "c", "d"], [None, "a", None, "c"])
    assert sk.roots == (0, 2)
    assert sk.order == (0, 2, 1, 3)
    assert sk.bones == ((0, 1), (2, 3))


def test_bone_lengths() -> None:
    sk = Skeleton.from_names(TWO_ARMS, TWO_ARM_PARENTS)
    positions = np.array(
        [
            [-400.0, 0.0, 1100.0],  # left_elbow
            [0.0, 0.0, 1400.0],  # shoulder_centre
            [200.0, 0.0, 1400.0],  # right_shoulder
            [200.0, 300.0, 1000.0],  # right_elbow
            [-200.0, 0.0, 1400.0],  # left_shoulder
        ]
    )
    lengths = sk.bone_lengths(positions)
    assert np.isnan(lengths[1])
    np.testing.assert_allclose(
        lengths[[0, 2, 3, 4]], [np.hypot(200, 300), 200, 500, 200], rtol=1e-12
    )


def test_single_joint() -> None:
    sk = Skeleton.from_names(["root"], [None])
    assert sk.order == (0,) and sk.roots == (0,) and sk.bones == ()
    assert np.isnan(sk.bone_lengths(np.zeros((1, 3)))).all()


def test_unknown_parent_names_both_joints() -> None:
    with pytest.raises(ValueError, match=r"'elbow'.*unknown parent 'shouldr'"):
        Skeleton.from_names(["shoulder", "elbow"], [None, "shouldr"])


def test_self_parent_names_the_joint() -> None:
    with pytest.raises(ValueError, match=r"'elbow' is its own parent"):
        Skeleton.from_names(["shoulder", "elbow"], [None, "elbow"])


def test_two_cycle_names_the_joints() -> None:
    with pytest.raises(ValueError, match=r"cycle: a -> b -> a"):
        Skeleton.from_names(["a", "b"], ["b", "a"])


def test_cycle_below_a_tail_names_only_the_cycle() -> None:
    with pytest.raises(ValueError, match=r"cycle: (b -> c -> b|c -> b -> c)$"):
        Skeleton.from_names(["root", "a", "b", "c"], [None, "b", "c", "b"])


def test_length_mismatch() -> None:
    # The message gives the two counts (it does not list joint names).
    with pytest.raises(ValueError, match=r"3 joints but 2 parents"):
        Skeleton.from_names(["a", "b", "c"], [None, "a"])
    with pytest.raises(ValueError, match=r"1 joints but 2 parents"):
        Skeleton.from_names(["a"], [None, "a"])


def test_duplicate_names_and_empty_are_rejected() -> None:
    with pytest.raises(ValueError, match="unique"):
        Skeleton.from_names(["a", "a"], [None, "a"])
    with pytest.raises(ValueError, match="at least one"):
        Skeleton.from_names([], [])


def test_direct_constructor_rejects_bad_parent_indices() -> None:
    with pytest.raises(ValueError, match=r"'b' has an invalid parent"):
        Skeleton(("a", "b"), (-1, 5))
    with pytest.raises(ValueError, match=r"'a' has an invalid parent"):
        Skeleton(("a", "b"), (0, -1))
    with pytest.raises(ValueError, match="differ in length"):
        Skeleton(("a", "b"), (-1,))
